"""The `rtctl` command as a user runs it: exit codes, one-line errors, files written."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rtctl.telemetry.mcap_format import read_topic


def rtctl(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtctl", *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def test_run_with_defaults_writes_an_mcap_under_runs(tmp_path: Path) -> None:
    proc = rtctl(tmp_path, "run", "--duration", "0.5")
    assert proc.returncode == 0, proc.stderr
    written = list((tmp_path / "runs").glob("rtctl-*.mcap"))
    assert len(written) == 1
    assert f"wrote {written[0]}" in proc.stdout
    assert "mse " in proc.stdout and "cycles 500" in proc.stdout and "overruns 0" in proc.stdout
    assert len(read_topic(written[0], "/control")) == 500


def test_run_takes_config_set_and_out(tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("duration_s: 0.3\nobserver: {kind: gms}\nsim: {friction: {kind: gms}}\n")
    out = tmp_path / "x" / "y.mcap"
    proc = rtctl(tmp_path, "run", "--config", str(cfg), "--set", "rate_hz=500", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert len(read_topic(out, "/control")) == 150


def test_bad_set_exits_2_with_one_line_and_no_traceback(tmp_path: Path) -> None:
    proc = rtctl(tmp_path, "run", "--set", "observer.kind=kalman")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "rtctl: config: observer.kind: expected one of none | lugre | gms, found 'kalman'"
    ]
    assert not (tmp_path / "runs").exists()  # nothing ran, nothing written


def test_bad_config_file_exits_2(tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("sim:\n  plant:\n    inertia: -1\n")
    proc = rtctl(tmp_path, "run", "--config", str(cfg))
    assert proc.returncode == 2
    assert "sim.plant.inertia: expected a number > 0" in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_unwritable_output_stops_before_the_run(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    proc = rtctl(tmp_path, "run", "--duration", "0.1", "--out", str(blocker / "run.mcap"))
    assert proc.returncode == 2
    assert proc.stderr.startswith("rtctl: run: cannot write")
    assert "Traceback" not in proc.stderr


def test_paper_runs_four_schemes_and_writes_a_summary(tmp_path: Path) -> None:
    proc = rtctl(tmp_path, "paper", "--seeds", "1", "--duration", "2", "--out", "p")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert {r["scheme"] for r in summary["runs"]} == {
        "pi-nofriction",
        "pi-friction",
        "pi-lugre",
        "pi-gms",
    }
    assert all(r["cycles"] == 2000 for r in summary["runs"])
    assert len(list((tmp_path / "p" / "mcap").glob("*.mcap"))) == 4
    assert (tmp_path / "p" / "results.parquet").exists()  # the same table rtctl sweep writes
    assert "PI + GMS observer" in proc.stdout and "[4/4]" in proc.stdout


@pytest.mark.skipif(Path("/sys/class/net/can0").exists(), reason="a real can0 is present")
def test_rig_config_without_its_bus_fails_with_one_line(tmp_path: Path) -> None:
    from rtctl.config.shipped import config_dir

    proc = rtctl(
        tmp_path,
        "run",
        "--config",
        str(config_dir() / "rig.yaml"),
        "--duration",
        "1",
        "--out",
        "rig.mcap",
    )
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtctl: cannot open CAN bus socketcan:can0")


GOLDEN = Path(__file__).resolve().parent / "data" / "golden-sine-pi-friction.mcap"
UNWRITABLE = "/proc/rtctl-no-such-dir/x"  # /proc refuses new entries, even to root
PAPER_SPEC = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"

BAD_ARGUMENTS = [
    (["run", "--duration", "0"], "rtctl: run: argument --duration: expected a number > 0"),
    (["run", "--duration", "nan"], "rtctl: run: argument --duration: expected a number > 0"),
    (["run", "--duration", "soon"], "rtctl: run: argument --duration: expected a number > 0"),
    (["run", "--out", f"{UNWRITABLE}/run.mcap"], "rtctl: run: cannot write"),
    (["run", "--config", "no-such.yaml"], "rtctl: config: cannot read no-such.yaml"),
    (["run", "--rerun", "9876"], "rtctl: run: argument --rerun: expected off | spawn"),
    (["run", "--set", "log.rerun=sav:x"], "rtctl: config: log.rerun: expected off | spawn"),
    (["paper", "--seeds", "0"], "rtctl: paper: argument --seeds: expected an integer >= 1"),
    (["paper", "--seeds", "1.5"], "rtctl: paper: argument --seeds: expected an integer >= 1"),
    (["paper", "--duration", "0"], "rtctl: paper: argument --duration: expected a number > 0"),
    (["paper", "--jobs", "-1"], "rtctl: paper: argument --jobs: expected an integer >= 0"),
    (["paper", "--first-seed", "-1"], "rtctl: paper: argument --first-seed: expected an integer"),
    (["paper", "--out", UNWRITABLE], "rtctl: paper: cannot write into"),
    (["bench", "--seconds", "0"], "rtctl: bench: argument --seconds: expected a number >= 1"),
    (["bench", "--repeats", "0"], "rtctl: bench: argument --repeats: expected an integer >= 1"),
    (["bench", "--json", f"{UNWRITABLE}/b.json"], "rtctl: bench: cannot write"),
    (["analyze", "nope.mcap"], "rtctl: analyze: cannot read nope.mcap"),
    (["analyze", "notes.txt"], "rtctl: analyze: notes.txt is not an MCAP file"),
    (["analyze", "."], "rtctl: analyze: . is a folder, not an MCAP file"),
    (["analyze", str(GOLDEN), "--from", "5", "--to", "2"], "rtctl: analyze: --from 5 must be"),
    (["analyze", str(GOLDEN), "--from", "-1"], "rtctl: analyze: argument --from: expected a"),
    (["analyze", str(GOLDEN), "--plot", UNWRITABLE], "rtctl: analyze: cannot write into"),
    (["replay", "notes.txt"], "rtctl: replay: notes.txt is not an MCAP file"),
    (["replay", "nope.mcap"], "rtctl: replay: cannot read nope.mcap"),
    (["replay", str(GOLDEN), "--rerun", "bogus"], "rtctl: replay: argument --rerun: expected"),
    (["replay", str(GOLDEN), "--rerun", "save:"], "rtctl: replay: argument --rerun: save needs"),
    (
        ["replay", str(GOLDEN), "--rerun", f"save:{UNWRITABLE}/a.rrd"],
        "rtctl: replay: argument --rerun: cannot write",
    ),
    (["export", "notes.txt", "--can", "out.asc"], "rtctl: export: notes.txt is not an MCAP file"),
    (["export", str(GOLDEN), "--can", "out.xyz"], "rtctl: export: --can: expected a file ending"),
    (["export", str(GOLDEN), "--can", f"{UNWRITABLE}/a.asc"], "rtctl: export: cannot write"),
    (["export", str(GOLDEN)], "rtctl: export: expected --can OUT or --signals OUT"),
    (["sweep", "no-such.yaml"], "rtctl: sweep: cannot read no-such.yaml"),
    (
        ["sweep", "s.yaml", "--jobs", "-1"],
        "rtctl: sweep: argument --jobs: expected an integer >= 0",
    ),
    (["sweep", str(PAPER_SPEC), "--out", UNWRITABLE], "rtctl: sweep: cannot write into"),
    (["sweep", str(PAPER_SPEC), "--address", "auto"], "rtctl: sweep: --address is for --engine"),
    (["sweep", str(PAPER_SPEC), "--engine", "dask"], "rtctl: sweep: argument --engine: invalid"),
    (["identify", "--model", "coulomb"], "rtctl: identify: argument --model: invalid choice"),
    (["identify", "--out", f"{UNWRITABLE}/f.yaml"], "rtctl: identify: cannot write"),
    (["identify", "--set", "identify.v_max=60"], "rtctl: config: identify.v_max: expected a"),
    (["tune"], "rtctl: tune: the following arguments are required: KEY=VALUE"),
    (["tune", "controller.kp"], "rtctl: config: --set: expected KEY=VALUE"),
    (["check", "--set", "check.command=0"], "rtctl: config: check.command: expected a number"),
    (["export", str(GOLDEN), "--signals", "s.txt"], "rtctl: export: --signals: expected a file"),
    (["export", str(GOLDEN), "--signals", f"{UNWRITABLE}/s.csv"], "rtctl: export: cannot write"),
    (["autotune", "--trials", "0"], "rtctl: autotune: argument --trials: expected an integer"),
    (["autotune", "--seeds", "0"], "rtctl: autotune: argument --seeds: expected an integer"),
    (["autotune", "--duration", "0"], "rtctl: autotune: argument --duration: expected a num"),
    (["autotune", "--judge-seeds", "1"], "rtctl: autotune: argument --judge-seeds: expected"),
    (["autotune", "--max-saturation", "-1"], "rtctl: autotune: argument --max-saturation:"),
    (["autotune", "--jobs", "-1"], "rtctl: autotune: argument --jobs: expected an integer"),
    (["autotune", "--robust", "150"], "rtctl: config: autotune.robust: expected a percentage"),
    (["autotune", "--robust", "some"], "rtctl: config: autotune.robust: expected none, interv"),
    (["autotune", "--engine", "dask"], "rtctl: autotune: argument --engine: invalid choice"),
    (["autotune", "--address", "auto"], "rtctl: sweep: --address is for --engine ray"),
    (["autotune", "--out", UNWRITABLE], "rtctl: autotune: cannot write into"),
    (["autotune", "--space", "no-such.yaml"], "rtctl: autotune: cannot read no-such.yaml"),
    (["fly"], "rtctl: argument command: invalid choice: 'fly'"),
    ([], "rtctl: the following arguments are required: command"),
]


@pytest.mark.parametrize(
    ("argv", "start"), BAD_ARGUMENTS, ids=[" ".join(a) or "(none)" for a, _ in BAD_ARGUMENTS]
)
def test_bad_arguments_exit_2_with_one_line_before_any_work(
    argv: list[str],
    start: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from rtctl.app.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.txt").write_text("not a recording\n")
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own refusals
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith(start), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]  # nothing ran or wrote
