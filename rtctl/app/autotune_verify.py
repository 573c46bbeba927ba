"""`rtctl autotune --verify`: the config's own settings, then the winner, on the configured
backend (the rig itself where it is `can`), a short segment each, and the same on the
simulated identified rig: what the rig measured beside what the search predicted.

Where the winner changes only keys a running loop may change (rtctl.config.changes.TUNABLE),
both segments are one run, the winner applied by a `schedule` entry halfway: both see one
reference, and the rig is not stopped and started between them. Otherwise (the estimator's
bandwidth is fixed at start) they are two runs on the same reference seed. Each run has the
config's safety settings, as every run does; the segments are short (`seconds` each).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rtctl.app import preflight
from rtctl.app.run import execute
from rtctl.config.changes import TUNABLE
from rtctl.config.loading import load_config_values
from rtctl.errors import RtctlError
from rtctl.offline.analyze import analyze


@dataclass(frozen=True)
class Segment:
    name: str  # "current" | "tuned"
    measured_mse: float  # what the backend's velocity measurement says
    predicted_mse: float  # the same, on the simulated identified rig
    near_zero_measured: float
    near_zero_predicted: float


def _tunable(key: str) -> bool:
    return any(key == t or key.startswith(t + ".") for t in TUNABLE)


def _runs(
    layers: list[Path], base: dict[str, Any], winner: dict[str, Any], seconds: float
) -> list[tuple[str, Any, float | None]]:
    """(name, config, start of the winner's segment in it, or None) for each run."""
    if all(_tunable(k) for k in winner):
        values = {**base, "duration_s": 2 * seconds, "schedule": [{"t": seconds, "set": winner}]}
        return [("both", preflight.check(load_config_values(layers, values)), seconds)]
    current = {**base, "duration_s": seconds}
    tuned = {**base, **winner, "duration_s": seconds}
    return [
        ("current", preflight.check(load_config_values(layers, current)), None),
        ("tuned", preflight.check(load_config_values(layers, tuned)), None),
    ]


def _measured(
    layers: list[Path],
    base: dict[str, Any],
    winner: dict[str, Any],
    seconds: float,
    folder: Path,
    tag: str,
) -> dict[str, tuple[float, float]]:
    found: dict[str, tuple[float, float]] = {}
    for name, config, _ in _runs(layers, base, winner, seconds):
        out = folder / f"{tag}-{name}.mcap"
        result = execute(config, out)
        if result.stats.safe_stop or result.interrupted:
            raise RtctlError(
                f"autotune --verify: the {tag} run stopped: {result.stats.stop_reason} "
                f"(its data is in {out})"
            )
        segments = analyze(out)["segments"]
        names = ["current", "tuned"] if name == "both" else [name]
        for seg_name, seg in zip(names, segments, strict=False):
            found[seg_name] = (seg["tracking"]["mse"], seg["near_zero_velocity"]["mse"])
    return found


def verify(
    layers: list[Path],
    user: dict[str, Any],
    tuning: dict[str, Any],
    winner: dict[str, Any],
    seconds: float,
    folder: Path,
) -> list[Segment]:
    """Both segments on the configured backend, then on the simulated identified rig."""
    folder.mkdir(parents=True, exist_ok=True)
    rig = _measured(layers, {**user, "schedule": []}, winner, seconds, folder, "rig")
    sim = _measured(layers, {**user, **tuning}, winner, seconds, folder, "predicted")
    return [Segment(n, rig[n][0], sim[n][0], rig[n][1], sim[n][1]) for n in ("current", "tuned")]


def format_verify(segments: list[Segment]) -> str:
    lines = [f"{'segment':<9}{'measured mse':>14}{'predicted':>12}{'near 0 meas':>13}{'pred':>11}"]
    for s in segments:
        lines.append(
            f"{s.name:<9}{s.measured_mse:>14.4g}{s.predicted_mse:>12.4g}"
            f"{s.near_zero_measured:>13.4g}{s.near_zero_predicted:>11.4g}"
        )
    return "\n".join(lines)
