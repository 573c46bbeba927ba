"""`rtctl analyze`: the figures of one or many runs, from their MCAP files alone.

Regimes where friction bites, as used here:
- near zero velocity: |reference| < NEAR_ZERO_RAD_S (0.01 rad/s), the Stribeck velocity of
  the paper's model, below which friction changes fastest with velocity;
- around reversals: within 0.25 s of a sign change of the reference.

Friction estimation compares the plant's true friction over each step with the observer's
estimate that was applied during that step (the compensation of the cycle before).
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import yaml

from rtctl.core.regimes import NEAR_ZERO_RAD_S, REVERSAL_WINDOW_S
from rtctl.protocol.busload import frame_bits
from rtctl.protocol.codec import load_protocol
from rtctl.telemetry import mcap_legacy, topics
from rtctl.telemetry.mcap_columns import (
    CAN_HEAD_WIDTH,
    can_frames_by_id,
    json_objects,
    read_columns,
    read_topic_bytes,
)
from rtctl.telemetry.mcap_format import read_metadata


def _tracking(error: np.ndarray) -> dict[str, float]:
    if error.size == 0:
        return {"mse": math.nan, "rms": math.nan, "max_abs": math.nan, "samples": 0}
    mse = float(np.mean(error**2))
    return {
        "mse": mse,
        "rms": math.sqrt(mse),
        "max_abs": float(np.max(np.abs(error))),
        "samples": int(error.size),
    }


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else math.nan


def _percentiles(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {k: math.nan for k in ("p50", "p99", "p99.9", "max")}
    p50, p99, p999 = np.percentile(x, [50, 99, 99.9])
    return {"p50": float(p50), "p99": float(p99), "p99.9": float(p999), "max": float(x.max())}


def _near_reversal(t: np.ndarray, reference: np.ndarray) -> np.ndarray:
    sign = np.sign(reference)
    flips = np.flatnonzero(sign[1:] * sign[:-1] < 0) + 1
    mask = np.zeros(t.size, dtype=bool)
    if flips.size:
        times = t[flips]
        idx = np.searchsorted(times, t)
        before = np.abs(t - times[np.clip(idx - 1, 0, times.size - 1)])
        after = np.abs(times[np.clip(idx, 0, times.size - 1)] - t)
        mask = np.minimum(before, after) <= REVERSAL_WINDOW_S
    return mask


def plant_rows_at(plant_t: np.ndarray, t: np.ndarray) -> np.ndarray:
    """For each cycle's time, the index of the plant row the device pushed for that cycle's
    SYNC (the same time stamp), or the last one before it."""
    return np.clip(np.searchsorted(plant_t, t, side="right") - 1, 0, plant_t.size - 1)


def _read_window(
    path: Path, t_from: float | None, t_to: float | None
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray], dict[str, Any]]:
    """The cycle and plant columns of the run within [t_from, t_to], and the raw topics (events,
    parameter changes, the heads of /can frames), in one pass over the file."""
    numeric = {
        topics.CONTROL: topics.CONTROL_FIELDS,
        topics.PLANT: topics.PLANT_FIELDS,
        topics.TIMING: topics.TIMING_FIELDS,
    }
    columns, raw = read_columns(
        path,
        numeric,
        t_from,
        t_to,
        raw=(topics.EVENTS, topics.PARAMS),
        heads={topics.CAN: CAN_HEAD_WIDTH},
    )
    lo = -math.inf if t_from is None else t_from
    hi = math.inf if t_to is None else t_to

    def window(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if t_from is None and t_to is None:
            return cols
        keep = (cols["t"] >= lo) & (cols["t"] <= hi)
        return {k: v[keep] for k, v in cols.items()}

    control, plant, timing = (window(columns[topic]) for topic in numeric)
    return control, plant, timing, raw


def analyze(
    path: str | Path, t_from: float | None = None, t_to: float | None = None
) -> dict[str, Any]:
    path = Path(path)
    c, p, tm, raw = _read_window(path, t_from, t_to)
    events = json_objects(raw[topics.EVENTS])
    # Tracking counts from the cycle the amplifier was enabled: before it nothing is controlled.
    enabled = [e["t"] for e in events if e["kind"] == "enabled"]
    controlled = c["t"] >= enabled[0] if enabled else np.ones(c["t"].size, dtype=bool)
    t = c["t"]
    duration = float(t[-1] - t[0]) + (float(t[1] - t[0]) if t.size > 1 else 0.0) if t.size else 0.0
    near_zero = (np.abs(c["reference"]) < NEAR_ZERO_RAD_S) & controlled
    reversal = _near_reversal(t, c["reference"]) & controlled

    def tracking(error: np.ndarray) -> dict[str, dict[str, float]]:
        return {
            "overall": _tracking(error[controlled]),
            "near_zero_velocity": _tracking(error[near_zero]),
            "around_reversals": _tracking(error[reversal]),
        }

    result: dict[str, Any] = {
        "file": str(path),
        "window_s": [float(t[0]), float(t[-1])] if t.size else [math.nan, math.nan],
        "cycles": int(t.size),
        # Against the measured velocity: what the controller saw. With a coarse encoder it is
        # mostly quantisation noise; "true_tracking" (simulation only) is the headline then.
        "tracking": tracking(c["error"]),
        "effort": {
            "u_rms": _rms(c["u"]),
            "u_pi_rms": _rms(c["u_pi"]),
            "u_comp_rms": _rms(c["u_comp"]),
        },
        "lost_feedback_cycles": int(np.count_nonzero(c["status"] != 0)),
    }
    true_error = None
    if p["t"].size and t.size:
        # The plant's state as the device sampled it for each cycle's SYNC (same time stamp).
        true_error = c["reference"] - p["velocity"][plant_rows_at(p["t"], t)]
        result["true_tracking"] = tracking(true_error)
        result["friction"] = _friction_estimate(c, p)
    result["timing_us"] = {
        "wake_latency": _percentiles(tm["wake_latency_us"]),
        "sync_to_feedback": _percentiles(tm["sync_to_feedback_us"]),
        "compute": _percentiles(tm["compute_us"]),
        "overruns": int(np.count_nonzero(tm["overrun"])),
    }
    result["can"] = _can_section(path, raw, events, duration, t_from, t_to)
    changes = json_objects(raw[topics.PARAMS])
    if changes:
        result["changes"] = changes
        result["segments"] = _segments(changes, t, c["error"], true_error, controlled, near_zero)
    result["events"] = dict(Counter(e["kind"] for e in events))
    stops = [e["message"] for e in events if e["kind"] == "stop"]
    result["stop"] = stops[-1] if stops else "not recorded (the run did not finish)"
    return result


def _friction_estimate(c: dict[str, np.ndarray], p: dict[str, np.ndarray]) -> dict[str, float]:
    """The observer's estimate against the plant's true friction: the estimate applied during
    a plant step is the compensation of the cycle before."""
    k = np.searchsorted(c["t"], p["t"], side="left") - 1
    ok = k >= 0
    error = p["friction"][ok] - c["u_comp"][k[ok]]
    return {"true_minus_estimated_rms": _rms(error), "true_rms": _rms(p["friction"][ok])}


def _can_section(
    path: Path,
    raw: dict[str, Any],
    events: list[dict[str, Any]],
    duration: float,
    t_from: float | None,
    t_to: float | None,
) -> dict[str, Any]:
    """The bus: frames by id against the protocol's, the load, and the driver's counters."""
    metadata = read_metadata(path).get("rtctl", {})
    known = _protocol_lengths(metadata)
    frames = can_frames_by_id(raw[topics.CAN])
    if frames is None:  # a file whose /can payloads do not lead with the id
        frames = mcap_legacy.frames_by_id_from_json(
            read_topic_bytes(path, [topics.CAN], t_from, t_to)[topics.CAN], known
        )
    can = _can(frames, known, duration, _bitrate(metadata))
    names = recorded_frame_names(metadata)
    can["frame_names"] = {
        key: names[int(key, 16)]
        for key in can["frames_per_s"]
        if key != "other" and int(key, 16) in names
    }
    link = [e for e in events if e["kind"] == "link"]
    if link:
        counters = orjson.loads(link[-1]["message"])
        can["late_or_stale_frames"] = counters.get("stale_frames", 0)
        can["malformed_frames"] = counters.get("malformed_frames", 0)
        can["duplicate_frames"] = counters.get("duplicate_frames", 0)
    return can


def _segments(
    changes: list[dict[str, Any]],
    t: np.ndarray,
    error: np.ndarray,
    true_error: np.ndarray | None,
    controlled: np.ndarray,
    near_zero: np.ndarray,
) -> list[dict[str, Any]]:
    """Tracking between settings changes: the stretch before the first, then from each
    change (the cycle it took effect at) to the next: one run, an A/B comparison."""
    starts = sorted({float(ch["t"]) for ch in changes})
    edges = [float(t[0]) if t.size else 0.0, *starts]
    out = []
    for i, lo in enumerate(edges):
        hi = edges[i + 1] if i + 1 < len(edges) else math.inf
        inside = (t >= lo) & (t < hi)
        keep = inside & controlled
        segment: dict[str, Any] = {
            "from_s": lo,
            "to_s": float(t[inside][-1]) if inside.any() else lo,
            "set": {ch["key"]: ch["new"] for ch in changes if i and float(ch["t"]) == lo},
            "tracking": _tracking(error[keep]),
            "near_zero_velocity": _tracking(error[keep & near_zero]),
        }
        if true_error is not None:
            segment["true_tracking"] = _tracking(true_error[keep])
            segment["true_near_zero_velocity"] = _tracking(true_error[keep & near_zero])
        out.append(segment)
    return out


def format_frames(result: dict[str, Any]) -> str:
    """The run's frames per second by id, named as its protocol names them."""
    can = result["can"]
    names = can.get("frame_names", {})
    rates = can["frames_per_s"]
    cells = [f"{key} {names.get(key, '?')} {rates[key]:.0f}/s" for key in rates if key != "other"]
    if "other" in rates:
        cells.append(f"ids not the protocol's {rates['other']:.0f}/s")
    return f"{Path(result['file']).name} frames: " + "; ".join(cells)


def format_segments(result: dict[str, Any]) -> str:
    """The segments of one run between its settings changes, one row each."""
    truth = "true_tracking" in result["segments"][0]
    head = (
        f"{'from s':>8}{'to s':>9}{'mse':>11}{'mse@v≈0':>11}{'mse meas':>11}  "
        f"{'truth' if truth else 'meas'}; changed at the start"
    )
    lines = [head]
    for s in result["segments"]:
        main = s["true_tracking"] if truth else s["tracking"]
        near = s["true_near_zero_velocity"] if truth else s["near_zero_velocity"]
        changed = ", ".join(f"{k}={v}" for k, v in s["set"].items()) or "(as started)"
        lines.append(
            f"{s['from_s']:>8.3f}{s['to_s']:>9.3f}{_cell(main['mse'], 11, '.4g')}"
            f"{_cell(near['mse'], 11, '.4g')}{_cell(s['tracking']['mse'], 11, '.4g')}  {changed}"
        )
    return "\n".join(lines)


def _bitrate(metadata: dict[str, str]) -> int:
    try:
        config = yaml.safe_load(metadata["config"])
        return int(config["can"]["bitrate"])
    except (KeyError, TypeError, ValueError):
        return 1_000_000


def _protocol_lengths(metadata: dict[str, str]) -> dict[int, int]:
    """Payload bytes by frame id of the protocol the run was recorded under (files from
    before the run recorded them: the packaged DBC's)."""
    try:
        recorded = orjson.loads(metadata["can_frames"])
        return {int(fid): int(n) for fid, n in recorded.items()}
    except (KeyError, TypeError, ValueError, AttributeError, orjson.JSONDecodeError):
        return dict(load_protocol().lengths)


def recorded_frame_names(metadata: dict[str, str]) -> dict[int, str]:
    """The frames' names as the run's protocol has them (files from before the run recorded
    them: the packaged DBC's)."""
    try:
        recorded = orjson.loads(metadata["can_frame_names"])
        return {int(fid): str(name) for fid, name in recorded.items()}
    except (KeyError, TypeError, ValueError, AttributeError, orjson.JSONDecodeError):
        return {f.frame_id: f.name for f in load_protocol().frames.values()}


def _can(
    frames: dict[int, tuple[int, int]], known: dict[int, int], duration: float, bitrate: int
) -> dict[str, Any]:
    """Frames per second by id (ids `known` to the run's protocol; the rest as "other") and
    the bus load, from the frames counted by id with their payload length."""
    ids = {fid: n for fid, (n, _) in frames.items() if fid in known}
    other = sum(n for fid, (n, _) in frames.items() if fid not in known)
    if other:
        ids[-1] = other  # ids the protocol does not have
    seconds = duration if duration > 0 else math.nan
    bits = sum(n * frame_bits(length, worst_case=False) for n, length in frames.values())
    return {
        "frames": sum(ids.values()),
        "frames_per_s": {
            (f"0x{fid:03X}" if fid >= 0 else "other"): n / seconds
            for fid, n in sorted(ids.items())
            if n
        },
        "bus_load_nominal": bits / seconds / bitrate,
        "bitrate": bitrate,
    }


def _cell(value: float, width: int, spec: str) -> str:
    """A figure, or "-" where there was nothing to measure (no sample near zero velocity in
    a short run, no plant truth on the rig)."""
    return f"{'-':>{width}}" if math.isnan(value) else f"{value:>{width}{spec}}"


def format_rows(results: list[dict[str, Any]]) -> str:
    """One row per run, side by side like the paper's Table II. Tracking is against the true
    velocity where the run was simulated, with the measured mse beside it; on a rig only the
    measured exists, and the column says so ("meas")."""
    head = (
        f"{'run':<32}{'truth':>6}{'mse':>11}{'max|e|':>10}{'mse@v≈0':>11}{'mse@rev':>11}"
        f"{'mse meas':>11}{'fric rms':>10}{'u rms':>8}{'wake p99':>10}{'overruns':>9}{'bus':>7}"
    )
    lines = [head]
    for r in results:
        tr = r.get("true_tracking", r["tracking"])
        fric = r.get("friction", {}).get("true_minus_estimated_rms", math.nan)
        lines.append(
            f"{Path(r['file']).name[:31]:<32}{'true' if 'true_tracking' in r else 'meas':>6}"
            f"{_cell(tr['overall']['mse'], 11, '.4g')}"
            f"{_cell(tr['overall']['max_abs'], 10, '.4g')}"
            f"{_cell(tr['near_zero_velocity']['mse'], 11, '.4g')}"
            f"{_cell(tr['around_reversals']['mse'], 11, '.4g')}"
            f"{_cell(r['tracking']['overall']['mse'], 11, '.4g')}{_cell(fric, 10, '.4g')}"
            f"{_cell(r['effort']['u_rms'], 8, '.3g')}"
            f"{_cell(r['timing_us']['wake_latency']['p99'], 10, '.0f')}"
            f"{r['timing_us']['overruns']:>9d}"
            f"{100 * r['can']['bus_load_nominal']:>6.1f}%"
        )
    return "\n".join(lines)
