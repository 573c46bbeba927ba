"""A CAN wire for lockstep simulation: a python-can interface (`interface="lockstep"`) that
joins buses in one process and one thread.

Why not python-can's `virtual` interface: it is built for threads. Each delivered frame is
deep-copied (about 4 µs) and passes through a locked `queue.Queue`, and each `recv` goes
through BusABC's timed retry loop: about 7 µs a frame, four frames a cycle, which made the
bus the largest single cost of a lockstep cycle. In lockstep the driver and the simulated rig
take turns on one thread (the driver's pump), so none of that protection is needed.

This wire keeps the semantics the driver relies on: every other bus on the channel receives
its own snapshot of each frame (a new `can.Message` sharing nothing mutable with the sender's,
which reuses its frames), frames arrive in order, `receive_own_messages` and receive filters
behave as on any python-can bus, and a closed bus raises `CanOperationError`.

What it does not do: wait. Nothing can arrive while its only thread is blocked in `recv`, so
an empty wire returns None at once whatever the timeout, and it must not be shared between
threads (the real-time simulation uses python-can's `virtual` bus, which is thread-safe).
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import can
from can import Message
from can.bus import BusABC

from rtctl.protocol.codec import payload

# channel -> the buses joined to it
_channels: dict[Any, list[LockstepBus]] = {}


class LockstepBus(BusABC):
    def __init__(
        self,
        channel: Any = "lockstep",
        receive_own_messages: bool = False,
        rx_queue_size: int = 0,
        **kwargs: Any,
    ) -> None:
        kwargs.pop("bitrate", None)  # a wire in memory has no bit timing
        super().__init__(channel=channel, **kwargs)
        self.channel_id = channel
        self.channel_info = f"lockstep wire {channel!r}"
        self.receive_own_messages = receive_own_messages
        # A bounded queue drops its oldest frames when full, as a controller's receive FIFO
        # (and python-can's virtual bus) does.
        self._queue: deque[can.Message] = deque(maxlen=rx_queue_size or None)
        # Where this bus's frames go, (queue, is_rx), kept current as buses join and leave so
        # that a send does not sort the channel's members each time.
        self._targets: list[tuple[deque[can.Message], bool]] = []
        self._members = _channels.setdefault(channel, [])
        self._members.append(self)
        _route(self._members)
        self._open = True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        timestamp = time.time()
        for queue, is_rx in self._targets:
            queue.append(_snapshot(msg, timestamp, self.channel_id, is_rx))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame that passes the filters, or None at once if there is none."""
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        queue = self._queue
        while queue:
            msg = queue.popleft()
            if self._filters is None or self._matches_filters(msg):
                return msg
        return None

    def shutdown(self) -> None:
        super().shutdown()
        if self._open:
            self._open = False
            self._members.remove(self)
            _route(self._members)
            if not self._members:
                _channels.pop(self.channel_id, None)


def _snapshot(msg: can.Message, timestamp: float, channel: Any, is_rx: bool) -> can.Message:
    """A receiver's own copy of `msg`, sharing nothing mutable with it: senders reuse and refill
    their frames. Every slot of python-can's Message is set here, without its constructor: the
    constructor's keyword handling and checks, run four times a cycle, cost more than the
    copy (tests/test_wire.py holds that every slot arrives)."""
    copy: can.Message = Message.__new__(Message)
    copy.timestamp = timestamp
    copy.arbitration_id = msg.arbitration_id
    copy.is_extended_id = msg.is_extended_id
    copy.is_remote_frame = msg.is_remote_frame
    copy.is_error_frame = msg.is_error_frame
    copy.channel = channel
    copy.dlc = msg.dlc
    copy.data = bytearray(payload(msg))
    copy.is_fd = msg.is_fd
    copy.is_rx = is_rx
    copy.bitrate_switch = msg.bitrate_switch
    copy.error_state_indicator = msg.error_state_indicator
    return copy


def _route(members: list[LockstepBus]) -> None:
    for bus in members:
        bus._targets = [
            (other._queue, other is not bus)
            for other in members
            if other is not bus or bus.receive_own_messages
        ]
