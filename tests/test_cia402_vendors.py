"""Bring-up against real vendors' dictionaries (tests/data/eds, README there), loaded into the
simulated drive so it answers as that drive would, and against the quirks drives have: a DCF
that names its node, a read-only SYNC COB-ID, no 0x1006, a narrow 0x60C2."""

from __future__ import annotations

import re
import uuid
from pathlib import Path

import pytest

from rtctl.app.backends import open_backend
from rtctl.app.run import execute
from rtctl.config import load_config
from rtctl.core.hal import BackendSinks
from rtctl.errors import HardwareError, RtctlError
from rtctl.protocol.cia402_eds import default_eds

EDS = Path(__file__).parent / "data" / "eds"


def overrides(eds: Path, *more: str) -> list[str]:
    return [
        f"can.channel=vendor-{uuid.uuid4()}",
        "protocol=cia402",
        f"cia402.eds={eds}",
        f"sim.cia402.eds={eds}",
        "cia402.sdo_timeout_s=0.05",
        *more,
    ]


def bring_up(eds: Path, *more: str) -> tuple[object, list[str]]:
    events: list[str] = []
    cfg = load_config(None, overrides(eds, *more))
    backend = open_backend(cfg, lambda: 0.0, BackendSinks(events=lambda *e: events.append(e[3])))
    try:
        backend.hardware.configure()
        return backend.hardware.bringup, events  # type: ignore[attr-defined]
    finally:
        backend.close()


def test_the_euservo_comes_up_runs_and_stops_with_the_rated_torque_from_the_config(
    tmp_path: Path,
) -> None:
    eds = EDS / "yiyou-EuServo-V1.4.eds"
    with pytest.raises(HardwareError, match=r"no 0x6076 \(motor rated torque\): set cia402"):
        bring_up(eds)
    result = execute(
        load_config(None, overrides(eds, "duration_s=2", "cia402.rated_torque_mnm=1000")),
        tmp_path / "euservo.mcap",
    )
    assert result.stats.stop_reason == "completed"
    assert result.extras["device"].counters.unsafe_commands == 0  # type: ignore[attr-defined]
    up, steps = bring_up(eds, "cia402.rated_torque_mnm=1000")
    # its TPDOs are acyclic by default (transmission type 0): made synchronous, read back
    assert any(
        s.startswith("wrote 0x1800:2 TPDO1 transmission type (every SYNC) = 0x1") for s in steps
    )
    assert up.identity["vendor_id"] == 0x668  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("file", "extra", "message"),
    [
        (
            "technosoft-iPOS.D.v1.04.eds",
            (),
            "does not support cyclic synchronous torque: 0x6502 = 0x001F0065 (profile position, "
            "profile velocity, homing, interpolated position); nothing was enabled",
        ),
        # its [DeviceCommissioning] says NodeId=0 (and is not the section CiA 306 names)
        (
            "technosoft-ISD860.dcf",
            ("cia402.node_id=null", "sim.cia402.node_id=3"),
            "no node id (an EDS names none: set cia402.node_id",
        ),
        ("technosoft-ISD860.dcf", (), "has no 0x6071 (target torque"),
        ("schunk-PRL120.eds", (), "has no 0x6071 (target torque"),
    ],
)
def test_a_drive_whose_dictionary_cannot_run_cst_is_refused_in_one_line(
    file: str, extra: tuple[str, ...], message: str
) -> None:
    with pytest.raises(RtctlError) as err:  # HardwareError, or ProtocolError for the file
        bring_up(EDS / file, *extra)
    assert message in str(err.value) and "\n" not in str(err.value)


def _variant(tmp_path: Path, edit: dict[str, tuple[str, str]], extra: str = "") -> Path:
    """rtctl's own dictionary with some lines of some sections replaced: {section: (old, new)}."""
    text = default_eds().read_text()
    for section, (old, new) in edit.items():
        head = f"[{section}]\n"
        start = text.index(head)
        end = text.find("\n[", start + 1)
        body = text[start:end].replace(old, new)
        assert body != text[start:end], (section, old)
        text = text[:start] + body + text[end:]
    path = tmp_path / "variant.eds"
    path.write_text(text + extra)
    return path


def test_a_dcfs_node_id_is_used_unless_the_config_names_one(tmp_path: Path) -> None:
    dcf = tmp_path / "drive.dcf"
    dcf.write_text(default_eds().read_text() + "\n[DeviceComissioning]\nNodeID=5\nBaudrate=1000\n")
    up, _ = bring_up(dcf, "cia402.node_id=null")
    assert up.node_id == 5 and up.tpdos[0].cob_id == 0x185  # type: ignore[attr-defined]
    up, _ = bring_up(dcf, "cia402.node_id=9")
    assert up.node_id == 9 and up.rpdo.cob_id == 0x209  # type: ignore[attr-defined]


def test_a_read_only_sync_cob_id_and_no_0x1006_are_met_not_refused(tmp_path: Path) -> None:
    eds = _variant(
        tmp_path,
        {"1005": ("AccessType=rw", "AccessType=ro"), "OptionalObjects": ("2=0x1006", "2=0x1008")},
    )
    text = eds.read_text()
    start = text.index("[1006]")
    eds.write_text(text[:start] + text[text.index("\n[", start + 1) + 1 :])
    up, steps = bring_up(eds)
    notes = up.notes  # type: ignore[attr-defined]
    assert any("0x1005 (SYNC COB-ID) is read-only" in n for n in notes)
    assert any(n.startswith("no 0x1006") for n in notes)
    assert not any("0x1006" in s and s.startswith("wrote") for s in steps)


def test_a_narrow_interpolation_period_is_kept_to_or_the_rate_refused(tmp_path: Path) -> None:
    eds = _variant(tmp_path, {"60C2sub1": ("HighLimit=255", "HighLimit=1")})
    _up, steps = bring_up(eds)  # 1 ms: value 1 at index -3 fits
    assert any(s.startswith("wrote 0x60C2:1 interpolation time period value = 0x1") for s in steps)
    with pytest.raises(HardwareError) as err:
        bring_up(eds, "rate_hz=500")  # 2 ms needs value 2 (or 20 at -4): beyond the limit
    assert re.search(
        r"0x60C2 allows 1\.\.1 × 10\^-6\.\.-3 s: no interpolation period of 2 ms", str(err.value)
    )


def test_a_configured_rated_torque_is_written_or_must_agree_with_a_read_only_one(
    tmp_path: Path,
) -> None:
    """The drive's per mille counts from its own 0x6076: the config's motor rated torque is
    written where the drive lets it be (and the simulated drive then scales by it), and where
    0x6076 is read-only it must agree, or bring-up refuses naming both."""
    up, steps = bring_up(default_eds(), "cia402.rated_torque_mnm=500")
    assert "wrote 0x6076:0 motor rated torque (mN·m) = 0x1f4, read back 0x1f4" in steps
    assert up.rated_torque_mnm == 500.0  # type: ignore[attr-defined]
    result = execute(
        load_config(None, overrides(default_eds(), "duration_s=2", "cia402.rated_torque_mnm=500")),
        None,
        record=False,
    )
    assert result.command_resolution == pytest.approx(0.0005)
    assert result.extras["device"].dictionary.rated_torque_mnm == 500.0  # type: ignore[attr-defined]
    assert result.stats.stop_reason == "completed"
    read_only = _variant(tmp_path, {"6076": ("AccessType=rw", "AccessType=ro")})
    bring_up(read_only, "cia402.rated_torque_mnm=1000")  # agrees: taken
    with pytest.raises(HardwareError, match=r"0x6076 \(motor rated torque\) is read-only at 1000"):
        bring_up(read_only, "cia402.rated_torque_mnm=500")
