"""What `rtctl autotune` hands over: the winner judged on fresh seeds beside the paper's gains
and the config's own (paired ratios, as the study does), `tuned.yaml`, and `report/`: the
history, the sensitivity of the objective to each setting, the settings at an edge of the
space."""

from __future__ import annotations

import csv
import json
import math
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
import yaml

from rtctl.app.autotune import TrialRecord, TuneRequest, best_trial, rebuild_study
from rtctl.app.autotune_space import Space, config_values
from rtctl.app.sweep import planned_run, sweep
from rtctl.app.sweep_engines import Engine, PlannedRun
from rtctl.config import RunConfig
from rtctl.config.loading import config_digest
from rtctl.offline.compare import Interval, mean_interval, paired_ratio

PAPER = {"controller.kp": 4.0, "controller.ki": 16.0, "observer.gain": 0.25}
METRICS = ("true_mse", "near_zero_true_mse")


@dataclass(frozen=True)
class Judged:
    """Each candidate's rows on the fresh seeds: nominal plant, and friction-drawn ones."""

    candidates: dict[str, dict[str, Any]]  # name to its config values
    nominal: dict[str, list[dict[str, Any]]]
    drawn: dict[str, list[dict[str, Any]]]  # empty lists without --robust

    def mean(self, name: str, metric: str = "true_mse", drawn: bool = False) -> Interval:
        rows = (self.drawn if drawn else self.nominal)[name]
        return mean_interval([float(r[metric]) for r in rows if _ok(r, metric)])

    def ratio(self, a: str, b: str, metric: str = "true_mse") -> Interval:
        """b's metric over a's, paired by seed on the nominal plant."""
        return paired_ratio(self.nominal[a], self.nominal[b], metric)

    def loss_to_drift(self, name: str) -> Interval:
        """How many times the candidate's mse on the drawn plants is its own on the nominal
        one, paired by seed: what it loses to friction it was not tuned on."""
        return paired_ratio(self.nominal[name], self.drawn[name], "true_mse")


def _ok(row: dict[str, Any], metric: str) -> bool:
    v = row.get(metric)
    return row.get("status") == "ok" and isinstance(v, (int, float)) and math.isfinite(v)


def candidates(config: RunConfig, winner: TrialRecord) -> dict[str, dict[str, Any]]:
    """The winner, the config's own settings, and the paper's gains (with the config's
    observer kind)."""
    paper = dict(PAPER)
    if config.observer.kind == "none":
        paper.pop("observer.gain")
    return {"tuned": config_values(winner.params), "current": {}, "paper": paper}


def judge(
    request: TuneRequest,
    chosen: dict[str, dict[str, Any]],
    seeds: list[int],
    drawn: list[dict[str, float]],
    out: Path,
    engine: Engine,
) -> Judged:
    """Every candidate on the fresh seeds, nominal and (where given) on fresh draws."""
    planned: dict[tuple[str, str], list[PlannedRun]] = {}
    for name, values in chosen.items():
        for plant, draws in (("nominal", [{}] * len(seeds)), ("drawn", drawn)):
            runs = []
            for seed, draw in zip(seeds, draws, strict=False):
                merged = {**request.base, **values, **draw, "reference.seed": seed}
                swept = {"candidate": name, "plant": plant, "reference.seed": seed}
                runs.append(planned_run(request.layers, merged, swept))
            planned[(name, plant)] = runs
    todo = {r.run_id: r for runs in planned.values() for r in runs}
    rows = {r["run_id"]: r for r in sweep(list(todo.values()), out, engine, True).rows}

    def got(name: str, plant: str) -> list[dict[str, Any]]:
        return [
            {**rows[r.run_id], "reference.seed": r.swept["reference.seed"]}
            for r in planned[(name, plant)]
            if r.run_id in rows
        ]

    return Judged(
        chosen,
        {n: got(n, "nominal") for n in chosen},
        {n: got(n, "drawn") for n in chosen},
    )


def _nested(values: dict[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for key, value in values.items():
        node = tree
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def tuned_fragment(
    config: RunConfig, records: list[TrialRecord], judged: Judged, identification: str
) -> str:
    """The config fragment of the winner, its predicted mse and provenance in comments."""
    best = best_trial(records)
    assert best is not None
    overall, near = judged.mean("tuned"), judged.mean("tuned", "near_zero_true_mse")
    vs_paper, vs_current = judged.ratio("paper", "tuned"), judged.ratio("current", "tuned")
    lines = [
        f"# rtctl autotune: {time.strftime('%Y-%m-%d %H:%M:%S')}; trial #{best.number} "
        f"of {len(records)}",
        f"# rig config sha256 {config_digest(config)[:12]}; identification: {identification}",
        f"# predicted true-velocity mse on {overall.n} fresh seeds (95 %): "
        f"overall {overall.text('.4g')}, near zero {near.text('.4g')}",
        f"# against the paper's gains: {vs_paper.text()}×; against the config's own: "
        f"{vs_current.text()}× (paired by seed)",
    ]
    body = yaml.safe_dump(_nested(config_values(best.params)), sort_keys=True)
    return "\n".join(lines) + "\n" + body


def importances(request: TuneRequest, records: list[TrialRecord]) -> dict[str, float]:
    """PED-ANOVA importances of each setting for the objective (Optuna's default
    evaluator: how much each setting's values differ between the good trials and all)."""
    feasible = [r for r in records if r.feasible]
    if len(feasible) < 4:
        return {}
    study = rebuild_study(request, feasible, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            found = optuna.importance.get_param_importances(study)
        except (RuntimeError, ValueError):  # too few distinct values of some setting
            return {}
    return {k: float(v) for k, v in found.items()}


def edges(space: Space, winner: TrialRecord) -> dict[str, str]:
    """Settings whose winning value sits at a bound of the space: widen it and search on."""
    found = {}
    for dim in space.dimensions:
        if dim.key in winner.params and (where := dim.at_edge(winner.params[dim.key])):
            found[dim.key] = where
    return found


def write_report(
    folder: Path,
    request: TuneRequest,
    records: list[TrialRecord],
    judged: Judged,
) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    best = best_trial(records)
    assert best is not None
    history = folder / "history.csv"
    keys = request.space.names()
    with history.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trial", "batch", *keys, "score", "feasible", "reason"])
        for r in records:
            cells = [r.params.get(k, "") for k in keys]
            w.writerow([r.number, r.batch, *cells, f"{r.score:.6g}", r.feasible, r.reason])
    names = list(judged.candidates)
    summary: dict[str, Any] = {
        "winner": {"trial": best.number, "params": best.params, "score": best.score},
        "candidates": judged.candidates,
        "fresh_seeds": {n: {m: asdict_interval(judged.mean(n, m)) for m in METRICS} for n in names},
        "paired_ratio_to_tuned": {
            n: asdict_interval(judged.ratio("tuned", n)) for n in names if n != "tuned"
        },
        "importances": importances(request, records),
        "at_edge": edges(request.space, best),
        "infeasible": sum(1 for r in records if not r.feasible),
    }
    if any(judged.drawn.values()):
        summary["loss_to_friction_drawn"] = {
            n: asdict_interval(judged.loss_to_drift(n)) for n in names
        }
    out = folder / "summary.json"
    out.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    text = folder / "summary.txt"
    text.write_text(format_summary(summary) + "\n")
    return [history, out, text, *_figure(folder, records)]


def asdict_interval(i: Interval) -> dict[str, float]:
    return {"mean": i.mean, "low": i.low, "high": i.high, "n": i.n}


def _text(d: dict[str, float]) -> str:
    return Interval(d["mean"], d["low"], d["high"], int(d["n"])).text(".4g")


def format_summary(s: dict[str, Any]) -> str:
    w = s["winner"]
    lines = [f"winner: trial #{w['trial']} {w['params']} (score {w['score']:.4g})"]
    lines.append("on the fresh seeds, true-velocity mse (95 %):")
    for name, m in s["fresh_seeds"].items():
        lines.append(
            f"  {name:<8} overall {_text(m['true_mse'])}  near zero "
            f"{_text(m['near_zero_true_mse'])}"
        )
    for name, r in s["paired_ratio_to_tuned"].items():
        lines.append(f"  {name} / tuned, paired: {_text(r)}×")
    for name, r in s.get("loss_to_friction_drawn", {}).items():
        lines.append(f"  {name} on the drawn friction / its own nominal: {_text(r)}×")
    if s["importances"]:
        cells = ", ".join(f"{k} {v:.2f}" for k, v in s["importances"].items())
        lines.append(f"sensitivity (PED-ANOVA importance): {cells}")
    for key, where in s["at_edge"].items():
        lines.append(f"at the {where} edge of the space: {key} (widen it and search on)")
    lines.append(f"infeasible trials: {s['infeasible']}")
    return "\n".join(lines)


def _figure(folder: Path, records: list[TrialRecord]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    done = [r for r in records if r.feasible]
    ax.semilogy([r.number for r in done], [r.score for r in done], ".", label="trial")
    best, line = math.inf, []
    for r in records:
        if r.feasible:
            best = min(best, r.score)
        line.append(best)
    ax.semilogy([r.number for r in records], line, "-", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("score (true-velocity mse)")
    ax.legend()
    fig.tight_layout()
    path = folder / "history.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
