"""The amplifier handshake as a state machine, case by case."""

from __future__ import annotations

from rtctl.config import SafetyConfig
from rtctl.core.amplifier import AmplifierHandshake, Phase
from rtctl.core.hal import DriveState, Measurement

DISABLED, ENABLING, ENABLED, FAULT = (
    DriveState.DISABLED,
    DriveState.ENABLING,
    DriveState.ENABLED,
    DriveState.FAULT,
)


def handshake(**safety: object) -> tuple[AmplifierHandshake, list[float]]:
    asked: list[float] = []
    names = {7: "overcurrent"}
    return (
        AmplifierHandshake(
            SafetyConfig(**safety),  # type: ignore[arg-type]
            asked.append,
            lambda code: names.get(code, f"code {code}"),
        ),
        asked,
    )


def test_waits_then_enables_once_then_runs() -> None:
    h, _ = handshake()
    m = Measurement(drive_state=DISABLED)
    assert [h.observe(t, m) for t in (0.0, 0.1)] == [Phase.WAITING, Phase.WAITING]
    m.drive_state = ENABLED
    phases = [h.observe(t, m) for t in (0.2, 0.3, 0.4)]
    assert phases == [Phase.ENABLED, Phase.RUNNING, Phase.RUNNING]


def test_not_enabled_in_time_stops() -> None:
    h, _ = handshake(enable_timeout_s=0.5)
    m = Measurement(drive_state=DISABLED)
    assert h.observe(0.5, m) == Phase.WAITING
    assert h.observe(0.501, m) == Phase.STOP
    assert h.reason == "amplifier did not enable within 0.5 s"


def test_fault_at_start_stops_unless_a_reset_is_allowed() -> None:
    h, asked = handshake()
    assert h.observe(0.0, Measurement(drive_state=FAULT)) == Phase.STOP
    assert "in fault at start" in h.reason and asked == []
    h, asked = handshake(reset_fault_at_start=True)
    m = Measurement(drive_state=FAULT)
    assert [h.observe(t, m) for t in (0.0, 0.1, 0.2)] == [Phase.WAITING] * 3
    assert asked == [0.0]  # asked once, at the first sight of the fault
    m.drive_state = ENABLED
    assert h.observe(0.3, m) == Phase.ENABLED


def test_running_amplifier_that_faults_or_disables_stops_naming_why() -> None:
    h, _ = handshake()
    m = Measurement(drive_state=ENABLED)
    h.observe(0.0, m)
    m.drive_state, m.fault_code = FAULT, 7
    assert h.observe(0.1, m) == Phase.STOP and h.reason == "amplifier fault: overcurrent"
    h, _ = handshake()
    h.observe(0.0, Measurement(drive_state=ENABLED))
    assert h.observe(0.1, Measurement(drive_state=DISABLED)) == Phase.STOP
    assert h.reason == "amplifier disabled itself"
    h, _ = handshake(reset_fault_at_start=True)
    h.observe(0.0, Measurement(drive_state=ENABLED))
    assert h.observe(0.1, Measurement(drive_state=FAULT)) == Phase.STOP  # never reset


def test_enabling_is_waiting_and_names_come_from_the_hardware() -> None:
    """A drive on its way (CiA 402's ready to switch on, switched on) is not yet enabled; a
    fault code the hardware does not name is shown as a code."""
    h, _ = handshake(enable_timeout_s=0.5)
    m = Measurement(drive_state=ENABLING)
    assert h.observe(0.1, m) == Phase.WAITING
    assert h.observe(0.6, m) == Phase.STOP
    h, _ = handshake()
    h.observe(0.0, Measurement(drive_state=ENABLED))
    assert h.observe(0.1, Measurement(drive_state=FAULT, fault_code=9)) == Phase.STOP
    assert h.reason == "amplifier fault: code 9"
