"""`rtctl identify`: the rig's friction model from experiments, run through the normal stack.

Each experiment is an ordinary run (`execute`: the same loop, driver, supervisor, limits and
MCAP recorder as `rtctl run`), one MCAP each, with the observer off:

1. staircase: the PI (identify.kp, identify.ki) holds log-spaced velocity levels from
   identify.v_min to identify.v_max, alternating direction so the travel stays near the
   start; each level's dwell is settle_s plus the longer of min_dwell_s and the time
   counts_per_level counts take at that speed (a coarse encoder waits longer at low speed);
2. breakaway: a command ramp from rest each way (rtctl.core.excitations:CommandRamp);
3. presliding: a command sine below Fc (rtctl.core.excitations:CommandSine).

The plan is checked against the safety section before anything moves (a level beyond
safety.max_velocity, a plan longer than identify.max_total_s), its total time printed, and
progress shown as each experiment ends. A fault mid-experiment is the run's safe stop: the
MCAP keeps its data, and identification stops naming the experiment.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from rtctl.app.run import RunResult, execute
from rtctl.config import RunConfig
from rtctl.config.loading import build_config, config_digest
from rtctl.config.schema import set_dotted, to_plain
from rtctl.core.plant_model import plant_parameters
from rtctl.errors import ConfigError, RtctlError
from rtctl.offline import identify_fit as fit

MODELS = ("stribeck", "lugre", "gms")
# What every experiment sets: the observer off (it is what is being identified), no CAN
# frames or live view, the MCAP where the experiment puts it.
EXPERIMENT: dict[str, Any] = {
    "observer.kind": "none",
    "log.can_frames": False,
    "log.rerun": "off",
    "log.out": None,
}
NO_INTERVAL = (math.nan, math.nan)
MIN_COUNT_RATE = 25.0  # counts/s: a slower level is not held smoothly on counts alone


class IdentifyError(RtctlError):
    """An experiment stopped (a fault, a limit) or gave too little to fit."""


@dataclass(frozen=True)
class Experiment:
    name: str
    config: RunConfig
    seconds: float


@dataclass
class Identified:
    model: str
    static: fit.StaticFit
    per_direction: dict[str, fit.StaticFit]
    breakaway: dict[str, float]
    presliding: fit.Presliding
    written: dict[str, Any]  # observer.model values as written
    notes: dict[str, str]  # per parameter: measured, or the documented choice and why
    experiments: list[dict[str, Any]] = field(default_factory=list)
    levels: list[fit.Level] = field(default_factory=list)
    damping_per_gain: float = 0.0
    rig_seconds: float = 0.0
    wall_seconds: float = 0.0


def _derive(base: RunConfig, sets: dict[str, Any]) -> RunConfig:
    plain = to_plain(base)
    plain["schedule"] = []
    for key, value in sets.items():
        set_dotted(plain, key, value)
    return build_config(plain)


def staircase_plan(config: RunConfig) -> tuple[tuple[float, ...], tuple[float, ...]]:
    ident = config.identify
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    n = ident.levels
    ratio = (ident.v_max / ident.v_min) ** (1.0 / (n - 1))
    speeds = [ident.v_min * ratio**i for i in range(n)]
    levels: list[float] = []
    dwell: list[float] = []
    for v in speeds:
        hold = ident.settle_s + max(ident.min_dwell_s, ident.counts_per_level * q / v)
        for sign in (1.0, -1.0):
            levels.append(sign * v)
            dwell.append(hold)
    return tuple(levels), tuple(dwell)


def plan(config: RunConfig) -> list[Experiment]:
    """The experiments, checked against the limits; a ConfigError before anything moves."""
    ident = config.identify
    safety = config.safety
    if ident.v_min >= ident.v_max:
        raise ConfigError("identify.v_min", f"below identify.v_max = {ident.v_max:g}", ident.v_min)
    if ident.v_max >= safety.max_velocity:
        raise ConfigError(
            "identify.v_max",
            f"a staircase inside safety.max_velocity (< {safety.max_velocity:g} rad/s)",
            ident.v_max,
        )
    if ident.ramp_stop_velocity >= safety.max_velocity:
        raise ConfigError(
            "identify.ramp_stop_velocity",
            f"below safety.max_velocity = {safety.max_velocity:g} rad/s",
            ident.ramp_stop_velocity,
        )
    levels, dwell = staircase_plan(config)
    if safety.position_window is not None:
        lo, hi = safety.position_window
        reach = max(abs(v) * d for v, d in zip(levels, dwell, strict=True))
        if reach >= min(-lo, hi):
            raise ConfigError(
                "identify.v_max",
                f"a staircase whose longest level ({reach:.3g} rad) stays inside "
                f"safety.position_window",
                ident.v_max,
            )
    stair_s = sum(dwell)
    stair = _derive(
        config,
        {
            **EXPERIMENT,
            "duration_s": stair_s,
            "reference.kind": "levels",
            "reference.levels": list(levels),
            "reference.dwell_s": list(dwell),
            "controller.kind": "pi",
            "controller.kp": ident.kp,
            "controller.ki": ident.ki,
            "controller.params": {},
        },
    )
    ramp_s = 2.0 + config.observer.model.fs * 3.0 / ident.ramp_rate  # to 3x the config's Fs
    experiments = [Experiment("staircase", stair, stair_s)]
    for name, direction in (("breakaway+", 1.0), ("breakaway-", -1.0)):
        experiments.append(
            Experiment(
                name,
                _derive(
                    config,
                    {
                        **EXPERIMENT,
                        "duration_s": ramp_s,
                        "reference.kind": "constant",
                        "reference.value": 0.0,
                        "controller.kind": "rtctl.core.excitations:CommandRamp",
                        "controller.params": {
                            "rate": ident.ramp_rate,
                            "direction": direction,
                            "stop_velocity": ident.ramp_stop_velocity,
                            "hold_s": 0.5,
                        },
                    },
                ),
                ramp_s,
            )
        )
    total = sum(e.seconds for e in experiments) + ident.sine_duration_s
    if total > ident.max_total_s:
        raise ConfigError(
            "identify.max_total_s",
            f"at least the plan's {total:.0f} s (or fewer levels, a higher v_min, "
            "fewer counts_per_level)",
            ident.max_total_s,
        )
    return experiments


def presliding_experiment(config: RunConfig, fc: float) -> Experiment:
    ident = config.identify
    return Experiment(
        "presliding",
        _derive(
            config,
            {
                **EXPERIMENT,
                "duration_s": ident.sine_duration_s,
                "reference.kind": "constant",
                "reference.value": 0.0,
                "controller.kind": "rtctl.core.excitations:CommandSine",
                "controller.params": {
                    "amplitude": ident.sine_share * fc,
                    "frequency_hz": ident.sine_frequency_hz,
                },
            },
        ),
        ident.sine_duration_s,
    )


def _run(exp: Experiment, folder: Path, say: Callable[[str], None]) -> tuple[Path, RunResult]:
    out = folder / f"{exp.name}.mcap"
    t0 = time.perf_counter()
    result = execute(exp.config, out)
    say(
        f"  {exp.name}: {result.simulated_s:.1f} s of rig time in "
        f"{time.perf_counter() - t0:.1f} s; {result.stats.stop_reason}; wrote {out}"
    )
    if result.stats.safe_stop or result.interrupted:
        raise IdentifyError(
            f"experiment {exp.name} stopped: {result.stats.stop_reason} (its data is in {out})"
        )
    return out, result


def identify(
    config: RunConfig, model: str, folder: Path, say: Callable[[str], None] = print
) -> Identified:
    if model not in MODELS:
        raise ConfigError("--model", " | ".join(MODELS), model)
    experiments = plan(config)
    total = sum(e.seconds for e in experiments) + config.identify.sine_duration_s
    say(
        f"rtctl identify: {len(experiments) + 1} experiments, {total:.0f} s of rig time "
        f"({config.clock}); MCAPs in {folder}"
    )
    folder.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    q = 2.0 * math.pi / config.encoder.counts_per_rev
    plant = plant_parameters(config.plant)
    damping_per_gain = plant.damping / plant.input_gain
    inertia = plant.inertia / plant.input_gain  # in command units per rad/s²
    done: list[dict[str, Any]] = []
    stair_path, _ = _run(experiments[0], folder, say)
    stair = experiments[0].config.reference
    levels = fit.staircase_levels(
        stair_path, stair.levels, stair.dwell_s, config.identify.settle_s, q
    )
    done.append({"name": "staircase", "file": str(stair_path), "levels": len(levels)})
    breakaway: dict[str, float] = {}
    for exp in experiments[1:]:
        path, _ = _run(exp, folder, say)
        breakaway[exp.name] = fit.breakaway(
            path, q, config.identify.breakaway_counts, config.identify.breakaway_travel
        )
        done.append({"name": exp.name, "file": str(path)})
    static = fit.fit_static(levels, damping_per_gain)
    fs_note = "fitted to the staircase"
    kept = fit.sliding(levels, damping_per_gain)
    # Slow levels the loop saw at fewer than MIN_COUNT_RATE counts a second are not held
    # smoothly through a velocity estimate, whatever their mean says.
    slow = sum(
        1
        for lv in kept
        if abs(lv.velocity) < 2.0 * static.vs and abs(lv.velocity) / q >= MIN_COUNT_RATE
    )
    lo, hi = static.interval["fs"]
    away = [abs(u) for u in breakaway.values() if math.isfinite(u)]
    trajectory: fit.BreakawayFit | None = None
    if away and (slow < 2 or (hi - lo) / 2.0 > 0.03 * static.fs):
        # The staircase could not hold the levels that pin Fs down (a coarse encoder
        # stick-slips there): Fs, vs and the contact's stiffness come from the breakaway
        # trajectories, simulated with the contact being identified (a GMS contact's
        # presliding can span counts, so its first count is no breakaway). The rest is
        # refitted with Fs held. A GMS contact has equal elements, as the fragment writes
        # them (fractions are not identified).
        gms = (
            dataclasses.replace(config.observer.model.gms, fractions=None)
            if model == "gms"
            else None
        )
        fits = [
            fit.fit_breakaway(folder / f"{name}.mcap", q, static.fc, static.sigma2, plant, gms)
            for name in breakaway
        ]
        fs_value = sum(f.fs for f in fits) / len(fits)
        trajectory = fit.BreakawayFit(
            fs_value,
            sum(f.vs for f in fits) / len(fits),
            sum(f.stiffness for f in fits) / len(fits),
            fits[0].samples,
        )
        spread = {
            name: (min(values), max(values)) if max(values) > min(values) else NO_INTERVAL
            for name, values in (("fs", [f.fs for f in fits]), ("vs", [f.vs for f in fits]))
        }
        fs_note = (
            f"from the breakaway trajectories, simulated (the staircase held {slow} "
            "resolved level(s) below 2·vs); the interval is the two directions' spread "
            "(nan where they agree exactly: a fit to edge times of whole counts)"
        )
        resolved = [lv for lv in levels if abs(lv.velocity) / q >= MIN_COUNT_RATE]
        static = fit.fit_static(resolved, damping_per_gain, fs=fs_value)
        static = dataclasses.replace(static, vs=trajectory.vs)
        static = dataclasses.replace(static, interval={**static.interval, **spread})
    per_direction = {}
    for name, sign in (("positive", 1.0), ("negative", -1.0)):
        mirrored = [
            dataclasses.replace(
                lv, target=abs(lv.target), velocity=sign * lv.velocity, command=sign * lv.command
            )
            for lv in levels
            if lv.target * sign > 0
        ]
        with contextlib.suppress(ValueError):
            per_direction[name] = fit.fit_static(mirrored, damping_per_gain)
    pre_exp = presliding_experiment(config, static.fc)
    pre_path, _ = _run(pre_exp, folder, say)
    done.append({"name": "presliding", "file": str(pre_path)})
    pre = fit.presliding(
        pre_path,
        config.identify.sine_frequency_hz,
        config.identify.sine_share * static.fc,
        inertia,
        q,
    )
    written, notes = _written(config, model, static, pre, inertia, q)
    notes["fs"] = fs_note
    if trajectory is not None:
        notes["vs"] = "from the breakaway trajectories, simulated (as fs)"
        if not pre.determined and pre.counts_peak_to_peak == 0:
            inside = (
                "from the breakaway trajectories, simulated: the presliding sine stayed "
                f"inside one count (it bounds the stiffness only from below, at "
                f"{pre.interval[0]:.4g})"
            )
            if model == "lugre":
                written["sigma0"] = trajectory.stiffness
                written["sigma1"] = fit.lugre_damping(trajectory.stiffness, inertia)
                notes["sigma0"] = inside
            elif model == "gms":
                written["gms"] = {**written["gms"], "stiffness": trajectory.stiffness}
                notes["gms.stiffness"] = inside + " (each element's)"
    return Identified(
        model,
        static,
        per_direction,
        breakaway,
        pre,
        written,
        notes,
        done,
        levels,
        damping_per_gain,
        total,
        time.perf_counter() - wall0,
    )


def _written(
    config: RunConfig,
    model: str,
    static: fit.StaticFit,
    pre: fit.Presliding,
    inertia: float,
    q: float,
) -> tuple[dict[str, Any], dict[str, str]]:
    base = to_plain(config.observer.model)
    written: dict[str, Any] = dict(base)
    written.update(
        {"fc": static.fc, "fs": max(static.fs, static.fc), "vs": static.vs, "sigma2": static.sigma2}
    )
    notes = {k: "fitted to the staircase" for k in ("fc", "fs", "vs", "sigma2")}
    stiffness, why = fit.choose_stiffness(pre)
    if model == "lugre":
        written["sigma0"] = stiffness
        notes["sigma0"] = why
        written["sigma1"] = fit.lugre_damping(stiffness, inertia)
        passive = fit.lugre_passive(written["sigma1"], static.sigma2, static.fs, static.fc)
        notes["sigma1"] = (
            "chosen, not fitted: bristle damping ratio 0.25 at the written σ0 and the plant's "
            f"inertia; the usual passivity condition {'holds' if passive else 'does not hold'}"
        )
    elif model == "gms":
        gms = dict(base["gms"])
        gms["stiffness"] = stiffness / gms["elements"]
        gms["fractions"] = None
        written["gms"] = gms
        notes["gms.stiffness"] = f"{why} (the total shared by {gms['elements']} equal elements)"
        notes["gms.attraction"] = "kept from the config: not identified by these experiments"
        notes["gms.damping"] = "kept from the config: not identified by these experiments"
    return written, notes


def fragment(config: RunConfig, result: Identified) -> str:
    """The YAML config fragment: observer.kind and observer.model as identified, each value's
    interval and how it was got in comments."""
    observer_kind = "none" if result.model == "stribeck" else result.model
    body = yaml.safe_dump(
        {"observer": {"kind": observer_kind, "model": result.written}}, sort_keys=False
    )
    s = result.static
    lines = [
        f"# rtctl identify --model {result.model}: {time.strftime('%Y-%m-%d %H:%M:%S')}",
        f"# rig config sha256 {config_digest(config)[:12]}; "
        f"{result.rig_seconds:.0f} s of experiments",
        "# 95 % intervals and how each value was got:",
    ]
    for name in fit.NAMES:
        lo, hi = s.interval[name]
        lines.append(f"#   {name}: [{lo:.6g}, {hi:.6g}] ({result.notes[name]})")
    lo, hi = result.presliding.interval
    lines.append(
        f"#   presliding stiffness: [{lo:.6g}, {hi:.6g}] "
        f"({result.presliding.counts_peak_to_peak} counts peak to peak)"
    )
    for name, note in result.notes.items():
        if name not in fit.NAMES:
            lines.append(f"#   {name}: {note}")
    lines.append(f"# hold-out rms of the static curve: {s.holdout_rms:.3g} (command units)")
    if result.model == "stribeck":
        lines.append("# a static model: written for reference; no dynamic observer uses it")
    return "\n".join(lines) + "\n" + body


def report(result: Identified, folder: Path) -> list[Path]:
    """Figures and a JSON of every figure into `folder`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    data = {
        "model": result.model,
        "static": result.static.as_dict(),
        "per_direction": {k: v.as_dict() for k, v in result.per_direction.items()},
        "breakaway": result.breakaway,
        "presliding": dataclasses.asdict(result.presliding),
        "written": result.written,
        "notes": result.notes,
        "experiments": result.experiments,
        "levels": [dataclasses.asdict(lv) for lv in result.levels],
        "rig_seconds": result.rig_seconds,
        "wall_seconds": result.wall_seconds,
    }
    path = folder / "identify.json"
    path.write_text(json.dumps(data, indent=2, default=float) + "\n")
    written.append(path)
    s = result.static
    v = np.geomspace(1e-4, 2.0, 300)
    fig, ax = plt.subplots(figsize=(7, 4))
    p = np.array([s.fc, s.fs, s.vs, s.sigma2])
    ax.semilogx(v, fit.static_curve(p, v), "k", label="fit")
    for sign, marker in ((1.0, "o"), (-1.0, "s")):
        pts = [lv for lv in result.levels if lv.target * sign > 0 and lv.velocity != 0.0]
        ax.semilogx(
            [abs(lv.velocity) for lv in pts],
            [abs(lv.command - result.damping_per_gain * lv.velocity) for lv in pts],
            marker,
            ms=4,
            mfc="none",
            label="levels, " + ("positive" if sign > 0 else "negative"),
        )
    for name, d in result.per_direction.items():
        q = np.array([d.fc, d.fs, d.vs, d.sigma2])
        ax.semilogx(v, fit.static_curve(q, v), "--", lw=0.8, label=f"fit, {name} only")
    for name, u in result.breakaway.items():
        if math.isfinite(u):
            ax.axhline(abs(u), color="tab:red", lw=0.6, ls=":", label=f"{name} at |u| {abs(u):.3g}")
    ax.set_xlabel("|velocity|, rad/s")
    ax.set_ylabel("friction, command units")
    ax.set_title(f"static curve: Fc {s.fc:.4g}, Fs {s.fs:.4g}, vs {s.vs:.3g}, σ2 {s.sigma2:.3g}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    figure = folder / "static-curve.png"
    fig.savefig(figure, dpi=110)
    plt.close(fig)
    written.append(figure)
    return written
