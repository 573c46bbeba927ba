"""`rtctl check` on a CiA 402 drive: the simulated drive passes every line, and each fault it
injects fails exactly the line that should catch it, with one line of what to look at; the
lines that need it skip."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rtctl.app.check import FAIL, PASS, SKIP, CheckLine, run_checks
from rtctl.config import load_config
from rtctl.config.shipped import config_dir

BRINGUP = ("dictionary", "node", "identity", "modes", "mapping", "bring-up")
LISTENING = ("bus", "emergency", "heartbeat", "round trip")
DRIVING = ("enable", "direction", "disable", "watchdog", "fault clear")
CHECKS = BRINGUP + LISTENING + DRIVING


def lines(*overrides: str, rig: bool = False) -> dict[str, CheckLine]:
    files = [config_dir() / "rig.yaml", config_dir() / "rig-cia402.yaml"] if rig else None
    config = load_config(files, ["protocol=cia402", *overrides])
    got = [line for line in run_checks(config) if line.name in CHECKS]
    assert [line.name for line in got] == list(CHECKS)
    return {line.name: line for line in got}


def test_the_simulated_cia402_drive_passes_every_check() -> None:
    result = lines()
    assert {line.outcome for line in result.values()} == {PASS}
    assert "device type 0x00020192 (CiA 402)" in result["identity"].figure
    assert "cyclic synchronous torque" in result["modes"].figure
    assert "TPDO1 0x181 statusword, position, torque" in result["mapping"].figure
    bring_up = result["bring-up"].figure
    bus_ms = float(bring_up.split("(")[1].split(" ms of the bus")[0])
    assert bus_ms < 1000.0  # bring-up within a second of bus time
    walked = "switch on disabled → ready to switch on → switched on → operation enabled"
    assert walked in result["enable"].figure
    assert "EMCY 0x8130" in result["watchdog"].figure  # the consumer's EMCY, decoded
    assert "SYNC to last TPDO" in result["round trip"].figure


def test_the_rig_config_on_a_simulated_cia402_drive_passes_every_check() -> None:
    result = lines("backend=sim", "can.interface=virtual", "clock=lockstep", rig=True)
    assert {line.outcome for line in result.values()} == {PASS}


AFTER_BRINGUP = set(LISTENING + DRIVING)
SERVO = set(DRIVING)
AFTER_EMERGENCY = {"heartbeat"} | SERVO


@pytest.mark.parametrize(
    ("fault", "failed", "skipped", "says"),
    [
        (
            "sim.cia402.faults.never_answers=true",
            "node",
            {"identity", "modes", "mapping", "bring-up"} | AFTER_BRINGUP,
            "no CANopen node 1 answers SDO",
        ),
        (
            "sim.cia402.faults.device_type=0x00020191",
            "identity",
            {"modes", "mapping", "bring-up"} | AFTER_BRINGUP,
            "names profile 401, not CiA 402",
        ),
        (
            "sim.cia402.faults.supported_modes=0x1",
            "modes",
            {"mapping", "bring-up"} | AFTER_BRINGUP,
            "does not support cyclic synchronous torque: 0x6502 = 0x00000001",
        ),
        (
            "sim.cia402.faults.sdo_abort_index=0x1A00",
            "mapping",
            {"bring-up"} | AFTER_BRINGUP,
            "0x06040041 (object cannot be mapped to the PDO)",
        ),
        (
            "sim.cia402.faults.emcy_at_s=0.3",
            "emergency",
            AFTER_EMERGENCY,
            "EMCY 0x2310 (continuous over current), error register 0x03",
        ),
        (
            "sim.cia402.faults.following_error_at_s=0.3",
            "emergency",
            AFTER_EMERGENCY,
            "EMCY 0x8611 (following error)",
        ),
        (
            "sim.cia402.faults.statusword_fault_at_s=0.3",
            "emergency",
            AFTER_EMERGENCY,
            "the drive reports a fault: error code 0x5441",
        ),
        (
            "sim.cia402.faults.bootup_at_s=0.3",
            "emergency",
            AFTER_EMERGENCY,
            "the drive reset itself (boot-up)",
        ),
        (
            "sim.cia402.faults.heartbeat_stops_at_s=0.3",
            "heartbeat",
            SERVO,
            "longest gap",
        ),
        (
            "sim.cia402.faults.no_heartbeat_consumer=true",
            "watchdog",
            {"fault clear"},
            "still operation enabled",
        ),
        ("sim.wiring.encoder_sign=-1", "direction", set(), "counts down"),
    ],
)
def test_each_cia402_fault_fails_exactly_its_check(
    fault: str, failed: str, skipped: set[str], says: str
) -> None:
    result = lines(fault)
    assert {k for k, v in result.items() if v.outcome == FAIL} == {failed}
    assert {k for k, v in result.items() if v.outcome == SKIP} == skipped
    line = result[failed]
    assert says in line.figure + line.hint
    # one line of what to look at: in the hint, or in the error itself
    assert line.hint or "look at" in line.figure
    assert "\n" not in line.figure + line.hint


def test_a_node_that_never_answers_prints_nothing_but_rtctls_own_lines() -> None:
    """canopen logs its own SDO abort; rtctl's line says it once."""
    cmd = [
        *(sys.executable, "-m", "rtctl", "check"),
        *("--set", "protocol=cia402", "--set", "sim.cia402.faults.never_answers=true"),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert done.stderr.strip() == "rtctl: check: 1 failed: node"
    assert "FAIL  node        no CANopen node 1 answers SDO" in done.stdout
