"""Offline analysis: a golden MCAP with its expected figures, the fast reader against mcap's
own, truncated files, CAN export through python-can, and the command line."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import can
import numpy as np
import orjson
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtctl.offline.analyze import NEAR_ZERO_RAD_S, analyze
from rtctl.offline.export import export_can
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_columns import (
    CAN_HEAD_WIDTH,
    _ColumnParser,
    can_frames_by_id,
    json_objects,
    numeric_columns,
    read_topic_bytes,
)
from rtctl.telemetry.mcap_format import iter_records, read_metadata, read_topic
from tests.conftest import run

DATA = Path(__file__).parent / "data"
GOLDEN = DATA / "golden-sine-pi-friction.mcap"
EXPECTED = json.loads((DATA / "golden-sine-pi-friction.json").read_text())


def test_golden_figures() -> None:
    """Every figure of the golden run, as recorded when the file was made (timing excepted:
    it holds the wall-clock measurements of that run)."""
    result = json.loads(json.dumps(analyze(GOLDEN)))
    for key, expected in EXPECTED.items():
        assert _close(result[key], expected), key


def _close(got: object, expected: object) -> bool:
    if isinstance(expected, dict):
        assert isinstance(got, dict) and set(got) == set(expected)
        return all(_close(got[k], v) for k, v in expected.items())
    if isinstance(expected, list):
        assert isinstance(got, list)
        return all(_close(g, e) for g, e in zip(got, expected, strict=True))
    if isinstance(expected, float):
        assert got == pytest.approx(expected, rel=1e-9, nan_ok=True)
        return True
    assert got == expected
    return True


def test_figures_agree_with_a_plain_reading_of_the_file() -> None:
    """The same figures computed the slow, obvious way, through mcap's own reader."""
    enabled = next(e["t"] for e in read_topic(GOLDEN, topics.EVENTS) if e["kind"] == "enabled")
    control = [c for c in read_topic(GOLDEN, topics.CONTROL) if c["t"] >= enabled]
    errors = np.array([c["error"] for c in control])
    reference = np.array([c["reference"] for c in control])
    result = analyze(GOLDEN)
    assert result["tracking"]["overall"]["mse"] == pytest.approx(np.mean(errors**2), rel=1e-12)
    assert result["tracking"]["overall"]["max_abs"] == np.max(np.abs(errors))
    near = np.abs(reference) < NEAR_ZERO_RAD_S
    assert result["tracking"]["near_zero_velocity"]["mse"] == pytest.approx(
        np.mean(errors[near] ** 2), rel=1e-12
    )
    plant = read_topic(GOLDEN, topics.PLANT)
    truth = {p["t"]: p["velocity"] for p in plant}  # the device samples at each SYNC's time
    true_errors = np.array([c["reference"] - truth[c["t"]] for c in control])
    assert result["true_tracking"]["overall"]["mse"] == pytest.approx(
        np.mean(true_errors**2), rel=1e-12
    )
    # no observer: the whole true friction is the estimation error
    friction = np.array([p["friction"] for p in plant[1:]])
    assert result["friction"]["true_minus_estimated_rms"] == pytest.approx(
        math.sqrt(np.mean(friction**2)), rel=1e-9
    )
    frames = read_topic(GOLDEN, topics.CAN)
    assert result["can"]["frames"] == len(frames)


def _readers_agree(path: Path, *, params: bool = True) -> None:
    every = [*topics.MESSAGES, *topics.SCHEMAS]
    ours = read_topic_bytes(path, every)
    for topic in every:
        theirs = [d for t, _, d in iter_records(path, [topic])]
        assert theirs or (topic == topics.PARAMS and not params), topic
        braces = topic == topics.EVENTS
        assert json_objects(ours[topic], braces_in_strings=braces) == theirs, topic
    assert read_metadata(path)["rtctl"]["version"]


def test_fast_reader_matches_mcaps_reader() -> None:
    """On the golden file (written by the mcap package's writer; no settings changed) ..."""
    _readers_agree(GOLDEN, params=False)


def test_fast_reader_matches_mcaps_reader_on_a_fresh_run(tmp_path: Path) -> None:
    """... and on a file the recorder writes now (the Foxglove SDK's writer, which puts each
    channel's record in the chunk of its first message), finished and cut short. A run of
    several chunks, with events (a fault and a stop) late in the file and settings changed
    on schedule."""
    result = run(
        tmp_path,
        "duration_s=6",
        "sim.faults.encoder_jump_at_s=5.5",
        "schedule=[{t: 2.0, set: {controller.kp: 5.0, observer.gain: 0.3}}]",
    )
    assert result.stats.safe_stop
    path = tmp_path / "run.mcap"
    _readers_agree(path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    ours = read_topic_bytes(cut, [topics.CONTROL, topics.CAN])
    for topic in (topics.CONTROL, topics.CAN):
        theirs = [d for t, _, d in iter_records(cut, [topic])]
        mine = json_objects(ours[topic])
        assert mine and mine == theirs[: len(mine)], topic


@given(
    st.lists(
        st.tuples(
            st.floats(allow_nan=False, allow_infinity=False),
            st.integers(-(10**12), 10**12),
            st.booleans(),
        ),
        min_size=1,
        max_size=50,
    )
)
def test_numeric_columns_parse_what_orjson_writes(rows: list[tuple[float, int, bool]]) -> None:
    """Payloads as the recorder writes them (each with its newline), as files from before
    have them (none), and parsed in batches of a few hundred bytes: the same columns."""
    messages = [{"t": a, "cycle": b, "overrun": c} for a, b, c in rows]
    with_newline = [topics.payload(m) for m in messages]
    assert all(
        p.endswith(b"\n") and orjson.loads(p) == m
        for p, m in zip(with_newline, messages, strict=True)
    )
    half = len(messages) // 2
    framings = {
        "newline": [b"".join(with_newline[:half]), b"".join(with_newline[half:])],
        "none": [b"".join(orjson.dumps(m) for m in messages)],
    }
    fields = ("t", "cycle", "overrun")
    for name, parts in framings.items():
        cols = numeric_columns(parts, fields)
        assert cols["t"].tolist() == [a for a, _, _ in rows], name
        assert cols["cycle"].tolist() == [float(b) for _, b, _ in rows], name
        assert cols["overrun"].tolist() == [float(c) for _, _, c in rows], name
    whole = numeric_columns(framings["none"], fields)
    with ThreadPoolExecutor(max_workers=1) as pool:
        for executor in (None, pool):  # in turn, and each batch on another thread
            small = _ColumnParser(fields, executor)
            small.BATCH_BYTES = 300
            for part in with_newline:
                small.feed(part)
            batched = small.result()
            assert all(batched[f].tolist() == whole[f].tolist() for f in fields)


def test_a_batch_that_does_not_parse_is_a_value_error_on_either_path() -> None:
    good = topics.payload({"t": 0.0, "cycle": 1})
    with ThreadPoolExecutor(max_workers=1) as pool:
        for executor in (None, pool):
            parser = _ColumnParser(("t", "cycle"), executor)
            parser.BATCH_BYTES = 1
            parser.feed(good)
            with pytest.raises(ValueError, match="do not parse as columns"):
                parser.feed(b'{"t": 1.0, "cycle": \n')  # raised here in turn, ...
                parser.result()  # ... by here from the other thread


@given(
    st.lists(
        st.tuples(
            st.sampled_from([0, 7, 0x080, 0x7FF, 0x1FFFFFFF]),
            st.binary(max_size=64),
            st.binary(min_size=CAN_HEAD_WIDTH, max_size=CAN_HEAD_WIDTH),
        ),
        min_size=1,
        max_size=40,
    )
)
def test_can_frames_are_counted_by_id_from_the_payloads_first_bytes(
    frames: list[tuple[int, bytes, bytes]],
) -> None:
    """Each /can payload's first bytes, whatever follows a short payload in its chunk: the
    counts by id and the first frame's length of each, as a full decoding finds them."""
    heads = b"".join(
        (topics.can_payload(0.25, fid, data, rx=True) + after)[:CAN_HEAD_WIDTH]
        for fid, data, after in frames
    )
    expected: dict[int, tuple[int, int]] = {}
    for fid, data, _ in frames:
        n, length = expected.get(fid, (0, len(data)))
        expected[fid] = (n + 1, length)
    assert can_frames_by_id([heads]) == expected
    old = orjson.dumps({"t": 0.25, "id": 7, "data": "00", "dir": "rx"})[:CAN_HEAD_WIDTH]
    assert can_frames_by_id([old]) is None  # a file from before: counted from the JSON


def test_can_frames_from_heads_match_the_frames_in_a_fresh_run(tmp_path: Path) -> None:
    """A fresh run's /can topic, read by heads, against every frame decoded by mcap's reader;
    whole and in a window."""
    run(tmp_path, "duration_s=1.5")
    path = tmp_path / "run.mcap"
    for window in ((None, None), (0.5, 1.0)):
        decoded = [
            d
            for _, log_time, d in iter_records(path, [topics.CAN])
            if window[0] is None or window[0] <= log_time / 1e9 <= window[1]
        ]
        expected: dict[int, tuple[int, int]] = {}
        for frame in decoded:
            n, length = expected.get(frame["id"], (0, frame["dlc"]))
            assert len(bytes.fromhex(frame["data"])) == frame["dlc"]
            expected[frame["id"]] = (n + 1, length)
        heads = read_topic_bytes(path, [], *window, heads={topics.CAN: CAN_HEAD_WIDTH})
        assert can_frames_by_id(heads[topics.CAN]) == expected
        assert len(expected) >= 4  # SYNC, command, feedback, status at least


def test_window_selects_by_time() -> None:
    part = analyze(GOLDEN, t_from=1.0, t_to=1.999)
    assert part["cycles"] == 1000
    assert part["window_s"] == pytest.approx([1.0, 1.999])
    assert part["can"]["frames_per_s"]["0x080"] == pytest.approx(1000.0)


def test_a_truncated_file_gives_what_it_holds(tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = GOLDEN.read_bytes()
    cut.write_bytes(data[: len(data) * 6 // 10])
    result = analyze(cut)
    assert 0 < result["cycles"] < 2500
    cycles = numeric_columns(
        read_topic_bytes(cut, [topics.CONTROL])[topics.CONTROL], topics.CONTROL_FIELDS
    )["cycle"]
    assert cycles.tolist() == list(range(len(cycles)))  # contiguous from the start
    assert result["stop"].startswith("not recorded")


def test_a_file_cut_anywhere_reads_as_a_contiguous_prefix(tmp_path: Path) -> None:
    """A killed writer can stop mid-record at any byte; both readers keep what is whole."""
    data = GOLDEN.read_bytes()
    cut = tmp_path / "cut.mcap"
    seen = []
    for k in range(1, 41):
        cut.write_bytes(data[: len(data) * k // 41 + k])  # odd offsets, inside records
        slow = [r["cycle"] for r in read_topic(cut, topics.CONTROL)]
        fast = numeric_columns(
            read_topic_bytes(cut, [topics.CONTROL])[topics.CONTROL], topics.CONTROL_FIELDS
        )["cycle"].tolist()
        assert slow == list(range(len(slow)))
        assert fast == slow[: len(fast)]
        seen.append(len(slow))
    assert seen == sorted(seen) and seen[-1] > seen[0]


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log", ".csv"])
def test_export_round_trips_through_python_cans_readers(tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"frames{suffix}"
    counts = export_can(GOLDEN, out)
    frames = read_topic(GOLDEN, topics.CAN)
    n = sum(counts.values())
    assert n == len(frames) and counts == Counter(f["id"] for f in frames)
    back = list(can.LogReader(str(out)))
    assert len(back) == n
    for f, m in zip(frames[:200], back[:200], strict=True):
        assert m.arbitration_id == f["id"]
        assert bytes(m.data) == bytes.fromhex(f["data"])


def rtctl(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtctl", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_cli_analyze_rows_json_and_plots(tmp_path: Path) -> None:
    other = tmp_path / "second.mcap"
    shutil.copy(GOLDEN, other)
    proc = rtctl("analyze", str(GOLDEN), str(other), "--plot", "figs", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split()[:4] == ["run", "truth", "mse", "max|e|"]
    assert lines[1].startswith("golden-sine-pi-friction") and lines[2].startswith("second")
    for name in ("golden-sine-pi-friction.png", "second.png", "comparison.png"):
        png = (tmp_path / "figs" / name).read_bytes()
        assert png.startswith(b"\x89PNG") and len(png) > 20_000
    js = rtctl("analyze", str(GOLDEN), "--json", cwd=tmp_path)
    assert json.loads(js.stdout)["tracking"]["overall"]["mse"] == pytest.approx(
        EXPECTED["tracking"]["overall"]["mse"]
    )


def test_cli_analyze_missing_file_is_exit_2(tmp_path: Path) -> None:
    proc = rtctl("analyze", "nope.mcap", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.strip() == (
        "rtctl: analyze: cannot read nope.mcap: No such file or directory"
    )


def test_cli_export(tmp_path: Path) -> None:
    proc = rtctl("export", str(GOLDEN), "--can", "out.blf", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("wrote 10052 frames to out.blf")


def test_the_table_shows_a_dash_where_nothing_was_measured() -> None:
    from rtctl.offline.analyze import format_rows

    whole = analyze(GOLDEN)
    empty = json.loads(json.dumps(whole))
    empty["file"] = "short.mcap"
    # a run that never neared zero velocity
    empty["true_tracking"]["near_zero_velocity"]["mse"] = math.nan
    head, full, short = format_rows([whole, empty]).splitlines()
    assert len(full) == len(short) == len(head)
    assert short.split()[4] == "-" and full.split()[4] != "-"
    assert short.split()[1:4] == full.split()[1:4] and "nan" not in short
    rig = json.loads(json.dumps(whole))
    del rig["true_tracking"]  # a rig: only the measured tracking exists, and the row says so
    assert format_rows([rig]).splitlines()[1].split()[1] == "meas"
