"""The amplifier's enable and fault-reset handshake, seen from the loop, in one state machine.

    waiting ──(reports enabled)──► enabled (this cycle: controllers start from the measured
       │                               state) ──► running
       │  in fault: stop, unless safety.reset_fault_at_start: ask for a reset once, keep waiting
       └─ not enabled within safety.enable_timeout_s: stop
    running ──(reports anything but enabled)──► stop, naming the fault

The driver keeps its own interlock below this (it never sends a non-zero command to an
amplifier it has not just seen enabled, and sends FaultReset only when asked), so a loop that
got this wrong still could not drive a disabled amplifier.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import IntEnum

from rtctl.config import SafetyConfig
from rtctl.core.hal import DriveState, Measurement


class Phase(IntEnum):
    WAITING = 0  # not enabled yet: command zero
    ENABLED = 1  # enabled this cycle: reset the controllers, then control
    RUNNING = 2
    STOP = 3  # `reason` says why


class AmplifierHandshake:
    def __init__(
        self,
        cfg: SafetyConfig,
        request_fault_reset: Callable[[float], None],
        describe_fault: Callable[[int], str] = lambda code: f"code {code}",
    ) -> None:
        self.cfg = cfg
        self.request_fault_reset = request_fault_reset
        self.describe_fault = describe_fault  # the hardware's: the drive's codes in words
        self.phase = Phase.WAITING
        self.reset_asked = False
        self.reason = ""

    def observe(self, t: float, m: Measurement) -> Phase:
        """Advance on this cycle's valid amplifier status; the phase the loop acts on."""
        state = m.drive_state
        if self.phase >= Phase.ENABLED:
            if state == DriveState.ENABLED:
                self.phase = Phase.RUNNING
            elif state == DriveState.FAULT:
                self._stop(f"amplifier fault: {self.describe_fault(m.fault_code)}")
            else:
                self._stop("amplifier disabled itself")
            return self.phase
        if state == DriveState.ENABLED:
            self.phase = Phase.ENABLED
        elif state == DriveState.FAULT and not self.cfg.reset_fault_at_start:
            self._stop("amplifier in fault at start (set safety.reset_fault_at_start to clear it)")
        elif state == DriveState.FAULT and not self.reset_asked:
            self.reset_asked = True
            self.request_fault_reset(t)
        elif t > self.cfg.enable_timeout_s:
            self._stop(f"amplifier did not enable within {self.cfg.enable_timeout_s:g} s")
        return self.phase

    def _stop(self, reason: str) -> None:
        self.phase = Phase.STOP
        self.reason = reason
