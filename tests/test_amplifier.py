"""The amplifier handshake as a state machine, case by case."""

from __future__ import annotations

from rtctl.config import SafetyConfig
from rtctl.core.amplifier import AmplifierHandshake, Phase
from rtctl.core.hal import Measurement
from rtctl.protocol.codec import AMP_DISABLED, AMP_ENABLED, AMP_FAULT, FAULT_OVERCURRENT


def handshake(**safety: object) -> tuple[AmplifierHandshake, list[float]]:
    asked: list[float] = []
    return AmplifierHandshake(SafetyConfig(**safety), asked.append), asked  # type: ignore[arg-type]


def test_waits_then_enables_once_then_runs() -> None:
    h, _ = handshake()
    m = Measurement(amplifier_state=AMP_DISABLED)
    assert [h.observe(t, m) for t in (0.0, 0.1)] == [Phase.WAITING, Phase.WAITING]
    m.amplifier_state = AMP_ENABLED
    phases = [h.observe(t, m) for t in (0.2, 0.3, 0.4)]
    assert phases == [Phase.ENABLED, Phase.RUNNING, Phase.RUNNING]


def test_not_enabled_in_time_stops() -> None:
    h, _ = handshake(enable_timeout_s=0.5)
    m = Measurement(amplifier_state=AMP_DISABLED)
    assert h.observe(0.5, m) == Phase.WAITING
    assert h.observe(0.501, m) == Phase.STOP
    assert h.reason == "amplifier did not enable within 0.5 s"


def test_fault_at_start_stops_unless_a_reset_is_allowed() -> None:
    h, asked = handshake()
    assert h.observe(0.0, Measurement(amplifier_state=AMP_FAULT)) == Phase.STOP
    assert "in fault at start" in h.reason and asked == []
    h, asked = handshake(reset_fault_at_start=True)
    m = Measurement(amplifier_state=AMP_FAULT)
    assert [h.observe(t, m) for t in (0.0, 0.1, 0.2)] == [Phase.WAITING] * 3
    assert asked == [0.0]  # asked once, at the first sight of the fault
    m.amplifier_state = AMP_ENABLED
    assert h.observe(0.3, m) == Phase.ENABLED


def test_running_amplifier_that_faults_or_disables_stops_naming_why() -> None:
    h, _ = handshake()
    m = Measurement(amplifier_state=AMP_ENABLED)
    h.observe(0.0, m)
    m.amplifier_state, m.fault_code = AMP_FAULT, FAULT_OVERCURRENT
    assert h.observe(0.1, m) == Phase.STOP and h.reason == "amplifier fault: overcurrent"
    h, _ = handshake()
    h.observe(0.0, Measurement(amplifier_state=AMP_ENABLED))
    assert h.observe(0.1, Measurement(amplifier_state=AMP_DISABLED)) == Phase.STOP
    assert h.reason == "amplifier disabled itself"
    h, _ = handshake(reset_fault_at_start=True)
    h.observe(0.0, Measurement(amplifier_state=AMP_ENABLED))
    assert h.observe(0.1, Measurement(amplifier_state=AMP_FAULT)) == Phase.STOP  # never reset
