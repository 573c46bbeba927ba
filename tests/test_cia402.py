"""The CiA 402 path end to end, in lockstep over the simulated bus: bring-up against the
simulated drive (what it wrote is what it reads back), the paper scenario through it, and
every injected fault ending in a safe stop, the drive told to stop and nothing lost."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest

from rtctl.app.backends import open_backend
from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.core.hal import BackendSinks, DriveState, Status
from rtctl.errors import HardwareError
from rtctl.protocol import cia402 as co
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_format import read_topic


def config(*overrides: str):  # type: ignore[no-untyped-def]
    return load_config(None, [f"can.channel=cia402-{uuid.uuid4()}", "protocol=cia402", *overrides])


def run(tmp_path: Path, *overrides: str):  # type: ignore[no-untyped-def]
    out = tmp_path / "run.mcap"
    return execute(config(*overrides), out), out


def test_bring_up_writes_what_it_reads_back_and_logs_each_step() -> None:
    events: list[tuple[float, str, str, str]] = []
    backend = open_backend(config(), lambda: 0.0, BackendSinks(events=lambda *e: events.append(e)))
    try:
        backend.hardware.configure()
        up = backend.hardware.bringup  # type: ignore[attr-defined]
        drive = backend.extras["device"].dictionary  # type: ignore[attr-defined]
    finally:
        backend.close()
    assert up.rpdo.names == ("controlword", "target_torque")
    assert [t.names for t in up.tpdos] == [
        ("statusword", "position", "torque"),
        ("velocity", "error_code"),
    ]
    # in the drive's own dictionary, as the driver left it
    assert drive.value(0x1600, 0) == 2 and drive.value(0x1600, 1) == 0x60400010
    assert drive.value(0x1A00, 0) == 3 and drive.value(0x1A00, 2) == 0x60640020
    assert drive.value(0x1800, 2) == co.SYNCHRONOUS and drive.value(0x6060, 0) == co.MODE_CST
    assert drive.value(0x1016, 1) == (127 << 16) | 100 and drive.value(0x1017, 0) == 100
    assert up.heartbeat_consumer and up.rated_torque_mnm == 1000.0
    steps = [e[3] for e in events if e[2] == "bring-up"]
    assert any(s.startswith("wrote 0x6060:0 modes of operation") for s in steps)
    assert steps[-2] == "NMT start (operational)" and steps[-1].startswith("done: ")
    assert up.bus_seconds(1_000_000) < 1.0  # of the bus's time, well inside a second


def _settled_max_true_error(out: Path, after_s: float) -> float:
    truth = {r["t"]: r["velocity"] for r in read_topic(out, topics.PLANT)}
    control = read_topic(out, topics.CONTROL)
    return max(abs(r["reference"] - truth[r["t"]]) for r in control if r["t"] >= after_s)


def test_the_paper_scenario_runs_through_the_simulated_drive(tmp_path: Path) -> None:
    """The CiA 402 path differs from the testbed's by its per-mille command, its RPDO acting
    at the next SYNC and its longer enable sequence: the testbed rig given the first two
    (sim.amplifier.command_step, apply_at_sync) tracks as the CiA 402 drive does once both
    are enabled, and the plain testbed path differently."""
    result, out = run(tmp_path, "duration_s=3")
    assert result.stats.stop_reason == "completed" and not result.stats.safe_stop
    like = tmp_path / "like.mcap"
    testbed_like = execute(
        load_config(
            None,
            [
                "duration_s=3",
                f"can.channel={uuid.uuid4()}",
                "sim.amplifier.command_step=0.001",
                "sim.amplifier.apply_at_sync=true",
            ],
        ),
        like,
    )
    plain = tmp_path / "plain.mcap"
    execute(load_config(None, ["duration_s=3", f"can.channel={uuid.uuid4()}"]), plain)
    ours, theirs = _settled_max_true_error(out, 1.0), _settled_max_true_error(like, 1.0)
    assert abs(ours / theirs - 1.0) < 0.002
    assert abs(_settled_max_true_error(plain, 1.0) / ours - 1.0) > 0.002
    assert 0.9 < result.stats.true_mse / testbed_like.stats.true_mse < 1.1
    ids = {f["id"] for f in read_topic(out, topics.CAN)}
    assert {co.SYNC_ID, 0x181, 0x281, 0x201, 0x701, 0x77F, 0x601, 0x581} <= ids
    device = result.extras["device"]
    assert device.counters.unsafe_commands == 0  # type: ignore[attr-defined]
    events = [e["message"] for e in read_topic(out, topics.EVENTS) if e["kind"] == "bring-up"]
    assert events and events[-1].startswith("done: ")


def _rpdos(out: Path) -> list[tuple[int, int]]:
    """(controlword, target torque) of every RPDO the driver sent."""
    sent = [f for f in read_topic(out, topics.CAN) if f["id"] == 0x201 and f["dir"] == "tx"]
    return [
        co.PdoCodec(0x201, (0x60400010, 0x60710010)).unpack(bytes.fromhex(f["data"])) for f in sent
    ]  # type: ignore[misc]


@pytest.mark.parametrize(
    ("fault", "reason"),
    [
        (
            "sim.cia402.faults.emcy_at_s=1.0",
            "amplifier fault: EMCY 0x2310 (continuous over current)",
        ),
        ("sim.cia402.faults.following_error_at_s=1.0", "following error"),
        (
            "sim.cia402.faults.statusword_fault_at_s=1.0",
            "amplifier fault: error code 0x5441",
        ),
        ("sim.cia402.faults.bootup_at_s=1.0", "the drive reset itself (boot-up mid-run)"),
        ("sim.faults.drop_feedback=0.95", "no valid feedback"),
    ],
)
def test_each_drive_fault_is_a_safe_stop_with_the_drive_told_to_stop(
    tmp_path: Path, fault: str, reason: str
) -> None:
    result, out = run(tmp_path, "duration_s=3", fault)
    assert result.stats.safe_stop and reason in result.stats.stop_reason
    assert result.stats.cycles < 1100 if "drop" not in fault else result.stats.cycles < 3000
    words = _rpdos(out)
    # the last frames: a quick stop or a disabling word, with no torque, and then disable
    tail = words[-2:]
    assert all(torque == 0 for _, torque in tail)
    assert tail[-1][0] == int(co.Command.DISABLE_VOLTAGE)
    assert any(
        cw in (int(co.Command.QUICK_STOP), int(co.Command.DISABLE_VOLTAGE)) for cw, _ in tail
    )
    # nothing lost from the file: every cycle's record is there, and the stop
    control = read_topic(out, topics.CONTROL)
    assert len(control) == result.stats.cycles
    stops = [e for e in read_topic(out, topics.EVENTS) if e["kind"] == "stop"]
    assert stops and reason in stops[-1]["message"]


def test_a_lost_drive_heartbeat_stops_when_the_feedback_watchdog_is_relaxed(tmp_path: Path) -> None:
    result, _ = run(
        tmp_path,
        "duration_s=3",
        "sim.cia402.faults.heartbeat_stops_at_s=1.0",
        "safety.heartbeat_timeout_s=0.3",
    )
    assert result.stats.safe_stop and "heartbeat lost" in result.stats.stop_reason
    # beats every 100 ms, the last at 0.9 s (the one due at 1.0 s is the first not sent): 0.3 s on
    assert 1195 <= result.stats.cycles <= 1205


def test_the_drive_faults_when_the_controllers_heartbeat_stops() -> None:
    """The drive's watch on the controller: enabled, then read on without writing (no RPDO,
    no heartbeat from the controller): the drive faults with 0x8130 within its consumer time,
    and the driver names it a watchdog fault."""
    backend = open_backend(config(), lambda: clock[0], BackendSinks())
    clock = [0.0]
    hw = backend.hardware
    try:
        hw.configure()
        hw.activate()
        for k in range(50):
            clock[0] = k * 1e-3
            hw.read()
            hw.write(0.0)
        assert hw.measurement.drive_state == DriveState.ENABLED
        faulted_at = None
        for k in range(50, 400):
            clock[0] = k * 1e-3
            assert hw.read() == Status.OK
            if hw.measurement.drive_state == DriveState.FAULT:
                faulted_at = k
                break
        assert faulted_at is not None and faulted_at * 1e-3 - 0.049 <= 0.100 + 2e-3
        assert hw.is_watchdog_fault(hw.measurement.fault_code)
        assert "heartbeat error" in hw.describe_fault(hw.measurement.fault_code)
    finally:
        backend.close()


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        ("sim.cia402.faults.never_answers=true", "no CANopen node 1 answers SDO"),
        ("sim.cia402.faults.device_type=0x00020191", "names profile 401, not CiA 402"),
        (
            "sim.cia402.faults.supported_modes=0x00000007",
            "does not support cyclic synchronous torque",
        ),
        (
            "sim.cia402.faults.sdo_abort_index=0x1A00",
            "writing 0x1A00:0 (TPDO1 mapping count, 0) = 0x0 was refused: 0x06040041 (object "
            "cannot be mapped to the PDO); nothing was enabled",
        ),
    ],
)
def test_a_drive_that_cannot_be_brought_up_is_one_line_with_nothing_enabled(
    fault: str, message: str
) -> None:
    cfg = config(fault, "cia402.sdo_timeout_s=0.05")
    backend = open_backend(cfg, lambda: 0.0, BackendSinks())
    try:
        with pytest.raises(HardwareError) as err:
            backend.hardware.configure()
        device = backend.extras["device"]
        assert device.state != co.State.OPERATION_ENABLED  # type: ignore[attr-defined]
        assert device.counters.rpdos == 0  # type: ignore[attr-defined]
    finally:
        backend.close()
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_command_is_quantised_to_per_mille_of_the_rated_torque(tmp_path: Path) -> None:
    """Each cycle's RPDO carries the loop's command in whole per mille of the rated torque
    (1 000 mN·m at a gear of 1: a step of 1 mN·m), and the run says so."""
    result, out = run(tmp_path, "duration_s=1")
    assert result.stats.stop_reason == "completed"
    assert result.command_resolution == pytest.approx(1e-3)
    assert "command in steps of 0.001" in result.summary()
    control = read_topic(out, topics.CONTROL)
    torques = [t for _, t in _rpdos(out)][: len(control)]  # one a cycle, then the disabling one
    enabled = [(c["u"], t) for c, t in zip(control, torques, strict=True) if c["u"] != 0.0]
    assert len(enabled) > 900
    assert all(t == round(u / 1e-3) for u, t in enabled)


def test_fuzzed_frames_on_the_drives_cob_ids_never_crash_the_driver_or_unlock_torque() -> None:
    """Frames of the wrong length, random payloads and SDO answers nobody asked for, on every
    COB-ID the driver listens to, every cycle: the driver counts them and goes on; a non-zero
    torque goes out only in a cycle whose statusword (real or not) said operation enabled."""
    import random

    import can

    cfg = config()
    clock = [0.0]
    backend = open_backend(cfg, lambda: clock[0], BackendSinks())
    fuzzer = can.Bus(interface="lockstep", channel=cfg.can.channel)
    hw = backend.hardware
    sent: list[tuple[object, bool, int]] = []
    rpdo = co.PdoCodec(0x201, (0x60400010, 0x60710010))
    rng = random.Random(7)
    ids = (0x181, 0x281, 0x081, 0x701, 0x581, 0x77F, 0x080)
    try:
        hw.configure()
        hw.activate()
        for k in range(3000):
            clock[0] = k * 1e-3
            for _ in range(rng.randrange(4)):
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
                fuzzer.send(
                    can.Message(arbitration_id=rng.choice(ids), data=data, is_extended_id=False)
                )
            hw.read()
            hw.write(0.2 if k % 3 else -0.2)
            # what went out (the RPDO frame is refilled each cycle) against what the driver saw
            _, torque = rpdo.unpack(bytes(hw._rpdo_frame.data))  # type: ignore[attr-defined,misc]
            sent.append((hw.state, hw._status_fresh, torque))  # type: ignore[attr-defined]
    finally:
        fuzzer.shutdown()
        backend.close()
    assert len(sent) >= 3000
    for state, fresh, torque in sent:
        assert torque == 0 or (state == co.State.OPERATION_ENABLED and fresh)
    c = hw.counters
    assert c.malformed_frames > 0 and c.unknown_frames > 0 and c.stale_frames > 0


def test_random_traffic_never_crashes_the_simulated_drive() -> None:
    import random

    import can

    backend = open_backend(config(), lambda: 0.0, BackendSinks())
    device = backend.extras["device"]
    rng = random.Random(11)
    try:
        for _ in range(5000):
            fid = rng.choice((0x000, 0x080, 0x201, 0x601, 0x77F, rng.randrange(0x800)))
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
            device.handle(can.Message(arbitration_id=fid, data=data, is_extended_id=False))  # type: ignore[attr-defined]
    finally:
        backend.close()


def test_the_cia402_path_runs_in_real_time_with_bring_up_on_a_notifier() -> None:
    """Real time: the simulated drive in its own thread on python-can's virtual bus, bring-up
    through a python-can Notifier that is stopped before the cycle reads the bus itself."""
    result = execute(config("duration_s=1.5", "clock=realtime"), None, record=False)
    assert result.stats.stop_reason == "completed"
    assert result.link.feedback > 0.5 * result.stats.cycles  # a shared host loses some to stalls
    assert result.extras["device"].counters.unsafe_commands == 0  # type: ignore[attr-defined]


def test_analyze_and_export_name_the_canopen_frames(tmp_path: Path) -> None:
    """A CiA 402 run records its protocol's frames: the analysis counts them by name and
    their bus load from their own lengths (the cycle's 332 bits nominal at 1 kHz, with the
    heartbeats and bring-up's SDO beside), and the export says what it wrote, by name."""
    from rtctl.offline.analyze import analyze
    from rtctl.offline.export import describe_counts, export_can

    _, out = run(tmp_path, "duration_s=2")
    can = analyze(out)["can"]
    names = can["frame_names"]
    assert names["0x080"] == "SYNC"
    assert names["0x181"] == "TPDO1 (statusword, position, torque)"
    assert names["0x201"] == "RPDO1 (controlword, target_torque)"
    assert names["0x77F"] == "controller heartbeat" and names["0x601"] == "SDO request"
    assert can["frames_per_s"]["0x281"] == pytest.approx(1000.0, rel=0.01)
    assert 0.332 < can["bus_load_nominal"] < 0.36
    counts = export_can(out, tmp_path / "run.blf")
    assert counts[0x080] == 2000
    text = describe_counts(out, counts)
    assert "0x080 SYNC 2000" in text and "0x281 TPDO2 (velocity, error_code) 2000" in text


def test_the_simulated_drives_fast_pdo_paths_agree_with_its_generic_ones() -> None:
    """The RPDO and TPDOs rtctl maps are packed by one struct; any other mapping goes through
    the dictionary's generic entries. Both give the same values."""
    import random

    from sim.cia402_dictionary import pack_entries, signed, unpack_entries
    from sim.cia402_pdos import Rpdo, Tpdo

    rpdo = Rpdo(0x201, (0x60400010, 0x60710010))
    assert rpdo.known  # the fast path is the one taken
    tpdo = Tpdo(0x181, 1, (0x60410010, 0x60640020, 0x60770010))
    assert tpdo.known
    rng = random.Random(3)
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(4))
        by_key = unpack_entries(rpdo.entries, data)
        assert by_key is not None
        assert rpdo.unpack(data) == (by_key[0x604000], signed(by_key[0x607100], 16))
        values = (
            rng.randrange(1 << 16),
            rng.randrange(-(1 << 31), 1 << 31),
            rng.randrange(-(1 << 15), 1 << 15),
            0,
            0,
            0,
        )
        generic = pack_entries(
            tpdo.entries, {0x604100: values[0], 0x606400: values[1], 0x607700: values[2]}
        )
        assert tpdo.pack(values) == generic
