"""The recorder: a separate process that drains the rings into an MCAP file.

In real time the loop never waits on it: rows go through shared-memory rings (see ring.py)
and the rare events through a pipe; a full ring drops and counts. In lockstep, where time is
virtual and may wait, the loop waits for room instead (`wait_for_room`), so nothing is lost
however far the loop outruns the writer. MCAP encoding, JSON and zstd compression all happen
here, on the other core, away from the loop's GIL.
"""

from __future__ import annotations

import contextlib
import io
import logging
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import orjson

from rtctl.config.rerun_mode import Off, RerunMode
from rtctl.errors import RecorderError
from rtctl.telemetry import topics
from rtctl.telemetry.ring import RingSpec, ShmRing

OFF = Off()

BATCH_ROWS = 512  # rows taken from one ring before looking at the others
# Frames one cycle can log, at most: SYNC, command and heartbeat sent; feedback, a duplicate,
# a delayed one, status, heartbeat and an error frame received. Lockstep pacing keeps room
# for this many per cycle.
FRAMES_PER_CYCLE = 16
PACE_SLEEP_S = 0.0005
IDLE_SLEEP_S = 0.002
# The file is flushed (chunk closed, written, OS buffers flushed) at least this often, so a
# process killed outright leaves everything up to the last flush readable.
FLUSH_INTERVAL_S = 0.5
CHUNK_BYTES = 1 << 20  # uncompressed, as the mcap libraries default


@dataclass
class RecorderStats:
    path: str
    messages: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    failure: str | None = None
    rerun_dropped: int = 0  # rows not streamed to Rerun (slow or absent viewer); MCAP has all


def check_writable(path: Path) -> None:
    """Fail before the run starts if the MCAP cannot be created where asked."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb"):
            pass
    except OSError as exc:
        raise RecorderError(f"cannot write {path}: {exc.strerror}") from None


class Recorder:
    """Owns the rings and the recorder process (parent side)."""

    def __init__(
        self,
        path: Path,
        metadata: dict[str, str],
        *,
        cycle_capacity: int,
        can_capacity: int,
        with_plant: bool,
        with_can: bool,
        time_base_ns: int,
        rerun: RerunMode = OFF,
        recording_name: str = "rtctl",
        nice: int = 0,
    ) -> None:
        check_writable(path)
        self.path = path
        self.cycle = ShmRing.create(topics.CYCLE_LAYOUT, cycle_capacity)
        self.plant = ShmRing.create(topics.PLANT_LAYOUT, cycle_capacity) if with_plant else None
        self.can = ShmRing.create(topics.CAN_LAYOUT, can_capacity) if with_can else None
        ctx = mp.get_context("spawn")
        self._conn, child_conn = ctx.Pipe()
        specs = {
            "cycle": self.cycle.spec,
            "plant": self.plant.spec if self.plant else None,
            "can": self.can.spec if self.can else None,
        }
        self._process = ctx.Process(
            target=_recorder_main,
            name="rtctl-recorder",
            daemon=True,
            args=(
                str(path),
                metadata,
                specs,
                time_base_ns,
                child_conn,
                rerun,
                recording_name,
                nice,
            ),
        )
        self._closed = False
        self._failure: str | None = None

    def failure(self) -> str | None:
        """Why the recorder stopped writing, if it did (a full disk, say); None while all is
        well. Cheap enough to ask every few dozen cycles."""
        if self._failure is None and not self._closed and self._conn.poll():
            try:
                reply = orjson.loads(self._conn.recv_bytes())
            except (EOFError, OSError):
                reply = {"error": "recorder: the recorder process died"}
            self._failure = str(reply.get("error", "recorder: unexpected message"))
        return self._failure

    def room(self) -> int:
        """Cycles the loop can run before some ring could fill (a cycle writes one cycle row,
        one plant row and at most FRAMES_PER_CYCLE frames)."""
        free = self.cycle.free()
        if self.plant is not None:
            free = min(free, self.plant.free())
        if self.can is not None:
            free = min(free, self.can.free() // FRAMES_PER_CYCLE)
        return free

    def wait_for_room(self) -> int:
        """Lockstep's pace (LockstepClock): return at once while the rings have room, else
        wait until the recorder has freed a quarter of them, so that a loop faster than its
        logger runs in bursts instead of polling every cycle. Returns the cycles that may run
        before asking again. A failed or dead recorder is not waited for: the loop learns of
        the failure from `failure()` and stops."""
        room = self.room()
        if room > 1:
            return room - 1
        wanted = max(2, self.cycle.capacity // 4)
        while room < wanted:
            if self.failure() is not None or not self._process.is_alive():
                return max(room - 1, 1)
            time.sleep(PACE_SLEEP_S)
            room = self.room()
        return room - 1

    def _release(self) -> None:
        for ring in (self.cycle, self.plant, self.can):
            if ring is not None:
                ring.close()
        self._conn.close()

    def start(self) -> None:
        """Start the process and wait until its file is open, so that an error surfaces
        before the loop starts; on failure everything is released."""
        try:
            self._process.start()
            if not self._conn.poll(30.0):
                raise RecorderError("the recorder process did not start in 30 s")
            reply = orjson.loads(self._conn.recv_bytes())
        except (EOFError, OSError) as exc:
            self.close()
            raise RecorderError(f"the recorder process died at start: {exc!r}") from None
        except RecorderError:
            self.close()
            raise
        if reply.get("error"):
            self.close()
            raise RecorderError(reply["error"])

    def event(self, t: float, level: str, kind: str, message: str) -> None:
        if not self._closed:
            self._conn.send_bytes(
                orjson.dumps(
                    {"op": "event", "t": t, "level": level, "kind": kind, "message": message}
                )
            )

    def param(
        self,
        t: float,
        cycle: int,
        key: str,
        old: object,
        new: object,
        source: str,
        received_t: float | None,
    ) -> None:
        """One setting changed at `cycle` (a /params record)."""
        if not self._closed:
            self._conn.send_bytes(
                orjson.dumps(
                    {
                        "op": "param",
                        "t": t,
                        "cycle": cycle,
                        "key": key,
                        "old": old,
                        "new": new,
                        "source": source,
                        "received_t": received_t,
                    }
                )
            )

    def close(
        self, abort_if: Callable[[], bool] | None = None, timeout_s: float = 120.0
    ) -> RecorderStats:
        """Drain everything, finish the file, and stop the process; if `abort_if` turns true
        while waiting (a second Ctrl-C), stop it at once instead: the file keeps what was
        flushed."""
        stats = RecorderStats(str(self.path))
        if self._closed:
            return stats
        self._closed = True
        try:
            if self._process.is_alive():
                try:
                    self._conn.send_bytes(orjson.dumps({"op": "stop"}))
                    deadline = time.monotonic() + timeout_s
                    while time.monotonic() < deadline:
                        if abort_if is not None and abort_if():
                            self._process.kill()
                            break
                        if not self._conn.poll(0.1):
                            continue
                        reply = orjson.loads(self._conn.recv_bytes())
                        if "messages" in reply:
                            stats.messages = reply["messages"]
                            stats.rerun_dropped = reply.get("rerun_dropped", 0)
                            break
                        self._failure = self._failure or reply.get("error")
                except (EOFError, OSError):
                    pass  # the process is gone; what it flushed is on disk
            if self._process.pid is not None:
                self._process.join(timeout=10.0)
                if self._process.is_alive():
                    self._process.kill()
        finally:
            stats.failure = self._failure
            for name, ring in (("cycle", self.cycle), ("plant", self.plant), ("can", self.can)):
                if ring is not None:
                    stats.dropped[name] = ring.dropped
            self._release()
        return stats


# -- the recorder process ------------------------------------------------------------------------


class _GuardedFile(io.RawIOBase):
    """The file the MCAP writer writes through, keeping the first OSError it met: the writer
    reports a failed write only as "a write method failed", and the reason a user needs
    ("No space left on device") would be lost."""

    def __init__(self, path: str) -> None:
        super().__init__()
        self._file = open(path, "wb")  # noqa: SIM115 (closed in close)
        self.error: OSError | None = None

    def _guard(self, call: Callable[..., Any], *args: Any) -> Any:
        try:
            return call(*args)
        except OSError as exc:
            if self.error is None:
                self.error = exc
            raise

    def write(self, data: Any) -> int:
        written: int = self._guard(self._file.write, data)
        return written

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        position: int = self._guard(self._file.seek, offset, whence)
        return position

    def tell(self) -> int:
        position: int = self._guard(self._file.tell)
        return position

    def flush(self) -> None:
        if not self._file.closed:  # RawIOBase.close flushes, after ours has closed the file
            self._guard(self._file.flush)

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def close(self) -> None:
        with contextlib.suppress(OSError):  # the error, if any, is already kept
            self._file.close()
        super().close()


class _WriterErrors(logging.Handler):
    """The MCAP writer logs, rather than raises, a write that fails while logging a message;
    keep the first such report for the failure message and print nothing."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.first: str | None = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.first is None:
            self.first = record.getMessage()


class _McapSink:
    """MCAP through the Foxglove SDK's writer (Rust): about 1 µs a message, where the mcap
    package's pure-Python writer takes about 6 µs, and a lockstep run writes 7 messages a
    cycle at 20 000 cycles a second. A chunk closes at CHUNK_BYTES or at the next `flush`
    (every FLUSH_INTERVAL_S), whichever comes first: what a killed process can lose.

    The writer logs, rather than raises, a write that fails inside `write`; `error()` tells,
    and the recorder asks after each block."""

    def __init__(self, path: str, metadata: dict[str, str], time_base_ns: int) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._errors = _WriterErrors()
        log = logging.getLogger("foxglove")
        log.addHandler(self._errors)
        log.propagate = False
        self.path = path
        self._file = _GuardedFile(path)
        self._context = foxglove.Context()
        self.channels: dict[str, Callable[..., None]] = {}
        self.counts: dict[str, int] = {}
        try:
            self.writer = foxglove.open_mcap(
                self._file,
                context=self._context,
                writer_options=MCAPWriteOptions(
                    compression=MCAPCompression.Zstd,
                    chunk_size=CHUNK_BYTES,
                    compression_threads=0,  # this process is the logger's one core
                ),
            )
            channels = [
                foxglove.Channel(
                    topic,
                    schema=foxglove.Schema(
                        name=message.full_name,
                        encoding="protobuf",
                        data=message.descriptor_set(),
                    ),
                    message_encoding="protobuf",
                    context=self._context,
                    metadata={
                        name: topics.DESCRIPTIONS[name]
                        for name, _ in message.fields
                        if name in topics.DESCRIPTIONS
                    },
                )
                for topic, message in topics.MESSAGES.items()
            ] + [
                foxglove.Channel(
                    topic,
                    schema=foxglove.Schema(name=name, encoding="jsonschema", data=schema),
                    message_encoding="json",
                    context=self._context,
                )
                for topic, (name, schema) in topics.SCHEMAS.items()
            ]
            for channel in channels:
                # The base channel takes bytes as they are; Channel.log type-checks each call.
                self.channels[channel.topic()] = channel.base.log
                self.counts[channel.topic()] = 0
            self.writer.write_metadata("rtctl", metadata)
        except RuntimeError as exc:  # FoxgloveError: the start of the file could not be written
            raise OSError(self.error() or str(exc)) from None
        self.time_base_ns = time_base_ns

    def write(self, topic: str, t: float, payload: bytes) -> None:
        self.counts[topic] += 1
        self.channels[topic](payload, self.time_base_ns + round(t * 1e9))

    def error(self) -> str | None:
        """Why writing failed, if it did: the OS's reason when there is one."""
        if self._file.error is not None:
            return self._file.error.strerror or str(self._file.error)
        return self._errors.first

    def flush(self) -> None:
        try:
            self.writer.flush()
        except RuntimeError as exc:  # FoxgloveError
            raise OSError(self.error() or str(exc)) from None
        if (problem := self.error()) is not None:
            raise OSError(problem)

    def finish(self) -> None:
        try:
            self.writer.close()
        except RuntimeError as exc:
            raise OSError(self.error() or str(exc)) from None
        finally:
            self._file.close()


_ENCODE_CONTROL = topics.block_encoder(topics.CYCLE_RECORD, topics.CONTROL)
_ENCODE_TIMING = topics.block_encoder(topics.CYCLE_RECORD, topics.TIMING)
_ENCODE_PLANT = topics.block_encoder(topics.PLANT_RECORD, topics.PLANT)


def _write_messages(sink: _McapSink, topic: str, times: list[float], data: bytes) -> None:
    """A block's messages of one fixed-layout topic, encoded back to back in `data`."""
    write, size = sink.write, topics.MESSAGES[topic].size
    for i, t in enumerate(times):
        write(topic, t, data[i * size : (i + 1) * size])


def _write_cycles(sink: _McapSink, block: Any) -> None:
    times = block[:, 0].tolist()
    _write_messages(sink, topics.CONTROL, times, _ENCODE_CONTROL(block))
    _write_messages(sink, topics.TIMING, times, _ENCODE_TIMING(block))


def _write_plant(sink: _McapSink, block: Any) -> None:
    _write_messages(sink, topics.PLANT, block[:, 0].tolist(), _ENCODE_PLANT(block))


def _write_can(sink: _McapSink, block: Any) -> None:
    encode = topics.can_payload
    for t, fid, dlc, rx, _pad, data in block.tolist():
        # numpy's S8 drops trailing zero bytes; the DLC says how many there were.
        sink.write(topics.CAN, t, encode(t, fid, data.ljust(dlc, b"\0")[:dlc], rx))


def _to_rerun(stream: Any, writer: Any, block: Any) -> None:
    """A ring block as columns for the Rerun stream (the same columns replay reads)."""
    if writer is _write_cycles:
        stream.feed(
            "cycle",
            {name: block[:, i].copy() for i, name in enumerate(topics.CYCLE_FIELDS)},
            len(block),
        )
    elif writer is _write_plant:
        stream.feed(
            "plant",
            {name: block[:, i].copy() for i, name in enumerate(topics.PLANT_FIELDS)},
            len(block),
        )
    else:
        stream.feed("can", block["t"].copy(), len(block))


def _recorder_main(
    path: str,
    metadata: dict[str, str],
    specs: dict[str, RingSpec | None],
    time_base_ns: int,
    conn: Connection,
    rerun: RerunMode = OFF,
    recording_name: str = "rtctl",
    nice: int = 0,
) -> None:
    # Ctrl-C reaches the whole process group; the parent decides when this process stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Behind the loop on a shared core: side by side in real time, plain 10 s runs' wake p99
    # 152/221/139/191 µs with the recorder at nice 10 against 169/369/173/201 µs at 0.
    os.nice(nice)
    stream = None
    try:
        sink = _McapSink(path, metadata, time_base_ns)
        if not isinstance(rerun, Off):
            from rtctl.telemetry.rerun_stream import RerunStream

            stream = RerunStream(rerun, recording_name)
        rings = [
            (ShmRing.attach(spec), writer)
            for key, writer in (
                ("cycle", _write_cycles),
                ("plant", _write_plant),
                ("can", _write_can),
            )
            if (spec := specs[key]) is not None
        ]
    except OSError as exc:  # the file: refused before the run starts
        reason = exc.strerror or str(exc)
        conn.send_bytes(orjson.dumps({"error": f"recorder: cannot write {path}: {reason}"}))
        return
    except Exception as exc:  # report, don't die silently: the parent is waiting
        conn.send_bytes(orjson.dumps({"error": f"recorder: {exc}"}))
        return
    conn.send_bytes(orjson.dumps({"ok": True}))
    stopping = False
    failed = False

    def fail(reason: str) -> None:
        nonlocal failed
        failed = True  # keep draining the rings so the loop never sees them full
        conn.send_bytes(orjson.dumps({"error": f"recorder: cannot write {path}: {reason}"}))

    next_flush = time.monotonic() + FLUSH_INTERVAL_S
    while True:
        # Rows pushed after this pass took from the rings but before it read "stop" are
        # still in them: only a pass that began already stopping, and found nothing, ends.
        drained_after_stop = stopping
        moved = 0
        for ring, writer in rings:
            block = ring.take(BATCH_ROWS)
            if len(block) and stream is not None:
                _to_rerun(stream, writer, block)
            if len(block) and not failed:
                writer(sink, block)
                if (problem := sink.error()) is not None:
                    fail(problem)
            moved += len(block)
        try:
            while conn.poll():
                msg = orjson.loads(conn.recv_bytes())
                if msg["op"] == "stop":
                    stopping = True
                elif msg["op"] == "param":
                    if not failed:
                        del msg["op"]
                        sink.write(topics.PARAMS, msg["t"], topics.payload(msg))
                elif stream is not None or not failed:
                    if stream is not None:
                        stream.feed("event", msg, 1)
                    if failed:
                        continue
                    sink.write(
                        topics.EVENTS,
                        msg["t"],
                        topics.payload({k: msg[k] for k in ("t", "level", "kind", "message")}),
                    )
        except (EOFError, OSError):
            stopping = True  # the parent is gone (killed): finish the file with what is here
        now = time.monotonic()
        if now >= next_flush and not failed:
            next_flush = now + FLUSH_INTERVAL_S
            try:
                sink.flush()
            except OSError as exc:
                fail(str(exc))
        if not moved:
            if drained_after_stop:
                break
            time.sleep(IDLE_SLEEP_S)
    if not failed:
        with contextlib.suppress(OSError):  # a disk that filled at the very end
            sink.finish()
    for ring, _ in rings:
        ring.close()
    rerun_dropped = stream.close() if stream is not None else 0
    with contextlib.suppress(OSError):
        conn.send_bytes(orjson.dumps({"messages": sink.counts, "rerun_dropped": rerun_dropped}))
