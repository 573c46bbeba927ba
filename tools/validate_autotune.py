"""`rtctl identify` then `rtctl autotune` on a simulated rig whose friction is drawn, not the
paper's: the winner on the true plant against the compensation study's grid and the paper's
gains, and the robust winners' loss to friction drift beside the plain one's.

For each plant (LuGre, GMS) at 4 096 counts with the `model` estimator: a truth drawn with
`--truth-seed` from rtctl.app.identify_validation's ranges; identify; autotune once per
`--robust` mode (`rtctl autotune` as a user runs it); the study's stage-1 grid (kp ∈ {4 … 64},
ki = kp², PI alone and the observer at k ∈ {0.02 … 16}) on the true plant with the
identified observer model, its best point chosen on the tuning seeds as the study does; then
every winner, the grid's best and the paper's gains on fresh seeds on the true plant, paired
by seed.

    python tools/validate_autotune.py --truth-seed 2027 [--plants lugre gms] [--trials 200]
        [--robust none 20] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from rtctl.app.autotune_space import config_values
from rtctl.app.identify import fragment, identify
from rtctl.app.identify_validation import draw_truths
from rtctl.app.sweep import planned_run, sweep
from rtctl.app.sweep_engines import LocalEngine, PlannedRun
from rtctl.config import load_config
from rtctl.offline.compare import best_setting, mean_interval, paired_ratio

KPS = [4.0, 8.0, 16.0, 32.0, 64.0]
GAINS = [0.02, 0.05, 0.1, 0.25, 1.0, 4.0, 16.0]
TUNING_SEEDS = [501, 502]
FRESH = list(range(901, 909))
PAPER = {"controller.kp": 4.0, "controller.ki": 16.0, "observer.gain": 0.25}


def rig_layer(truth: dict[str, Any], folder: Path) -> Path:
    """The simulated rig: the drawn truth as its friction, 4 096 counts, the model estimator."""
    friction = {k: v for k, v in truth.items() if not k.startswith("gms.")}
    if truth["kind"] == "gms":
        friction["gms"] = {
            "stiffness": truth["gms.stiffness"],
            "attraction": truth["gms.attraction"],
        }
    layer = {
        "sim": {"friction": friction},
        "encoder": {"counts_per_rev": 4096, "velocity_source": "model"},
        "observer": {"kind": truth["kind"]},
        "log": {"can_frames": False},
    }
    path = folder / "rig.yaml"
    path.write_text(yaml.safe_dump(layer, sort_keys=False))
    return path


def plan(
    layers: list[Path], points: dict[str, dict[str, Any]], seeds: list[int], duration: float
) -> dict[str, list[PlannedRun]]:
    runs: dict[str, list[PlannedRun]] = {}
    for name, values in points.items():
        runs[name] = []
        for seed in seeds:
            merged = {**values, "reference.seed": seed, "duration_s": duration, "log.out": None}
            swept = {"point": name, "reference.seed": seed}
            runs[name].append(planned_run(layers, merged, swept))
    return runs


def execute(
    runs: dict[str, list[PlannedRun]], out: Path, jobs: int
) -> dict[str, list[dict[str, Any]]]:
    todo = {r.run_id: r for rs in runs.values() for r in rs}
    rows = {r["run_id"]: r for r in sweep(list(todo.values()), out, LocalEngine(jobs), True).rows}
    return {
        name: [
            {**rows[r.run_id], "reference.seed": r.swept["reference.seed"]}
            for r in rs
            if r.run_id in rows
        ]
        for name, rs in runs.items()
    }


def grid(kind: str) -> dict[str, dict[str, Any]]:
    points = {}
    for kp in KPS:
        points[f"PI {kp:g}"] = {
            "controller.kp": kp,
            "controller.ki": kp * kp,
            "observer.kind": "none",
        }
        for k in GAINS:
            points[f"PI {kp:g} + {kind} {k:g}"] = {
                "controller.kp": kp,
                "controller.ki": kp * kp,
                "observer.kind": kind,
                "observer.gain": k,
            }
    return points


def _interval(rows: list[dict[str, Any]]) -> dict[str, float]:
    m = mean_interval([float(r["true_mse"]) for r in rows if r.get("true_mse")])
    return {"mean": m.mean, "low": m.low, "high": m.high, "n": m.n}


def _ratio(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> dict[str, float]:
    r = paired_ratio(a, b, "true_mse")
    return {"mean": r.mean, "low": r.low, "high": r.high, "n": r.n}


def one_plant(kind: str, args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    folder.mkdir(parents=True, exist_ok=True)
    truth = draw_truths(args.truth_seed, 1 if kind == "lugre" else 0, 1 if kind == "gms" else 0)[0]
    rig = rig_layer(truth, folder)
    t0 = time.perf_counter()
    config = load_config([rig], [])
    result = identify(config, kind, folder / "identify", say=lambda s: None)
    identified = folder / "identified.yaml"
    identified.write_text(fragment(config, result))
    report: dict[str, Any] = {"truth": truth, "identify_wall_s": time.perf_counter() - t0}
    layers = [rig, identified]
    winners: dict[str, dict[str, Any]] = {}
    for robust in args.robust:
        out = folder / f"autotune-{robust}"
        command = [
            sys.executable,
            "-m",
            "rtctl",
            "autotune",
            "--config",
            str(rig),
            "--config",
            str(identified),
            "--trials",
            str(args.trials),
            "--seeds",
            "2",
            "--duration",
            str(args.duration),
            "--robust",
            robust,
            "--jobs",
            str(args.jobs),
            "--out",
            str(out),
        ]
        if out.exists():
            command.append("--resume")
        t = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        summary = json.loads((out / "report" / "summary.json").read_text())
        winners[f"autotune {robust}"] = config_values(summary["winner"]["params"])
        report[f"autotune {robust}"] = {
            "wall_s": time.perf_counter() - t,
            "winner": summary["winner"],
            "loss_to_friction_drawn": summary.get("loss_to_friction_drawn", {}).get("tuned"),
            "judged_on_identified": summary["fresh_seeds"]["tuned"],
        }
    tuning = execute(
        plan(layers, grid(kind), TUNING_SEEDS, args.duration), folder / "grid", args.jobs
    )
    rows = [{**r, "point": name} for name, rs in tuning.items() for r in rs]
    (best,) = best_setting(rows, ["point"], "true_mse")
    points = {**winners, f"grid best ({best})": grid(kind)[best], "paper": PAPER}
    fresh = execute(plan(layers, points, FRESH, args.duration), folder / "fresh", args.jobs)
    grid_name = f"grid best ({best})"
    report["fresh"] = {name: _interval(rs) for name, rs in fresh.items()}
    report["ratio_to_grid_best"] = {n: _ratio(fresh[grid_name], fresh[n]) for n in winners}
    report["ratio_to_paper"] = {n: _ratio(fresh["paper"], fresh[n]) for n in [*winners, grid_name]}
    return report


def _cell(x: dict[str, float] | None) -> str:
    """A mean and its 95 % interval, or a dash where there is none."""
    return f"{x['mean']:.3g} [{x['low']:.3g}, {x['high']:.3g}]" if x else "—"


def render(data: dict[str, Any]) -> str:
    lines = []
    for kind, r in data["plants"].items():
        t = r["truth"]
        lines.append(
            f"**{kind}** truth (seed {data['truth_seed']}): Fs {t['fs']:.4g}, Fc {t['fc']:.4g}, "
            f"vs {t['vs']:.4g}, σ2 {t['sigma2']:.4g}, σ0 {t['sigma0']:.4g}; 4 096 counts, model "
            "estimator.\n"
        )
        lines.append(
            "| on the true plant, 8 fresh seeds | true mse [95 %] | × grid best | × paper |"
        )
        lines.append("|---|---|---|---|")
        for name, m in r["fresh"].items():
            g = r["ratio_to_grid_best"].get(name)
            p = r["ratio_to_paper"].get(name)
            lines.append(f"| {name} | {_cell(m)} | {_cell(g)} | {_cell(p)} |")
        lines.append("")
        for key, v in r.items():
            if key.startswith("autotune "):
                loss = v["loss_to_friction_drawn"]
                lines.append(
                    f"- {key}: {data['trials']} trials in {v['wall_s']:.0f} s wall; on the "
                    f"identified plant with its friction ±20 % off, "
                    f"{loss['mean']:.3g}× [{loss['low']:.3g}, {loss['high']:.3g}] its own "
                    "nominal mse"
                    if loss
                    else f"- {key}: {v['wall_s']:.0f} s wall"
                )
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    from rtctl.app.provenance import stamp, write_figure

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--truth-seed", type=int, required=True)
    parser.add_argument("--plants", nargs="+", default=["lugre", "gms"])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--robust", nargs="+", default=["none", "20"])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/validate-autotune"))
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    started = stamp()  # what ran is the checkout as it was now, not at the end
    data = {
        "truth_seed": args.truth_seed,
        "trials": args.trials,
        "plants": {k: one_plant(k, args, args.out / k) for k in args.plants},
    }
    print(render(data))
    if args.json:
        print(
            f"wrote {write_figure(args.json, 'tools/validate_autotune.py', data, started=started)}"
        )


if __name__ == "__main__":
    main()
