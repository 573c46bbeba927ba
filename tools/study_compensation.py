"""The compensation study: on a rig with real sensing and an imperfect friction model, does a
friction observer beat the best-tuned plain PI, where, and by how much?

Stage 1 (config/studies/compensation-tune.yaml): every scheme's gains on every sensing, the
observer's model exact, two tuning seeds. Each (plant, sensing, scheme) keeps the setting with
the lowest mean true-velocity mse among those that completed on every seed.
Stage 2 (config/studies/compensation-evaluate.yaml): the winners on 8 fresh seeds, the
observers also with their model mismatched. Compared seed by seed with the best PI of the same
plant and sensing (paired: the same reference noise), overall and near zero velocity.

Both stages are sweeps (results.parquet under OUT/tune and OUT/evaluate; a second call resumes
and reruns nothing). Writes OUT/study.json (every figure), OUT/table.md (the README's table)
and the figure.

    python tools/study_compensation.py [--out runs/study] [--jobs N] [--engine local|ray]
        [--figure docs/study-mismatch.png]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import yaml

from rtctl.app.sweep import main_progress, plan, plan_spec, read_spec, sweep
from rtctl.app.sweep_engines import PlannedRun, make_engine
from rtctl.config.shipped import config_dir
from rtctl.offline.compare import Interval, Row, best_setting, mean_interval, paired_ratio

STUDIES = config_dir() / "studies"
GAINS = ("controller.kp", "controller.ki", "observer.gain")
PLANTS = {"lugre": "LuGre plant", "gms": "GMS plant"}


def sensing(row: Row) -> str:
    if row["encoder.velocity_source"] == "device":
        return "ideal"
    return f"{row['encoder.counts_per_rev']} counts, {row['encoder.velocity_source']}"


def scheme(row: Row) -> str:
    return "PI" if row["observer.kind"] == "none" else f"PI + {row['observer.kind']}"


def winners(rows: list[Row]) -> dict[tuple[str, str, str], dict[str, Any]]:
    """(plant, sensing, scheme) to the tuned setting: the swept keys that define it."""
    cells: dict[tuple[str, str, str], list[Row]] = {}
    for r in rows:
        cells.setdefault((r["sim.friction.kind"], sensing(r), scheme(r)), []).append(r)
    chosen = {}
    for cell, group in sorted(cells.items()):
        values = best_setting(group, GAINS, "true_mse")
        first = next(r for r in group if tuple(r[k] for k in GAINS) == values)
        keys = (*GAINS, "encoder.counts_per_rev", "encoder.velocity_source")
        chosen[cell] = {
            **{k: first[k] for k in keys},
            "sim.friction.kind": first["sim.friction.kind"],
            "observer.kind": first["observer.kind"],
        }
    return chosen


def grid_edges(runs: list[PlannedRun]) -> dict[str, set[Any]]:
    """The smallest and largest value each gain took in stage 1: a winner there may not be
    the optimum, only the grid's best."""
    edges = {}
    for key in GAINS:
        values = sorted({r.swept[key] for r in runs})
        edges[key] = {values[0], values[-1]}
    return edges


def evaluation_runs(
    chosen: dict[tuple[str, str, str], dict[str, Any]],
) -> tuple[list[PlannedRun], dict[str, tuple[str, str, str, str]]]:
    """Stage 2's runs, and each run id's (plant, sensing, scheme, mismatch): each mismatch
    row of the template's group is planned as settings of its own, so its label is known
    (the run ids, hashes of the effective config, are what a zip of the group would give)."""
    template = read_spec(STUDIES / "compensation-evaluate.yaml")
    group = dict(template["zip"][0])
    labels = group.pop("mismatch")
    rows = [{k: v[i] for k, v in group.items()} for i in range(len(labels))]
    runs: list[PlannedRun] = []
    cell_of: dict[str, tuple[str, str, str, str]] = {}
    for cell, setting in chosen.items():
        # PI alone has no model to mismatch: the exact row only
        pairs = list(zip(labels, rows, strict=True)) if cell[2] != "PI" else [("exact", {})]
        for label, mismatch in pairs:
            spec = {"set": {**template["set"], **setting, **mismatch}, "seeds": template["seeds"]}
            for run in plan_spec(spec, STUDIES):
                runs.append(run)
                cell_of[run.run_id] = (*cell, label)
    return runs, cell_of


def compare(
    rows: list[Row],
    cell_of: dict[str, tuple[str, str, str, str]],
    chosen: dict[tuple[str, str, str], dict[str, Any]],
) -> list[dict[str, Any]]:
    """Per plant, sensing, scheme and mismatch: the means and the paired ratios to the PI."""
    by_cell: dict[tuple[str, str, str, str], list[Row]] = {}
    for r in rows:
        if r["run_id"] in cell_of:
            by_cell.setdefault(cell_of[r["run_id"]], []).append(r)
    results = []
    for (plant, sense, name, mismatch), group in sorted(by_cell.items()):
        pi = by_cell.get((plant, sense, "PI", "exact"), [])
        entry: dict[str, Any] = {
            "plant": plant,
            "sensing": sense,
            "scheme": name,
            "mismatch": mismatch,
            "completed": sum(r["stop_reason"] == "completed" for r in group),
            "runs": len(group),
        }
        for metric in ("true_mse", "near_zero_true_mse", "mse"):
            entry[metric] = _as_dict(mean_interval([_value(r, metric) for r in group]))
            entry[f"{metric}_vs_pi"] = _as_dict(paired_ratio(pi, group, metric))
        entry["gains"] = {k: chosen[(plant, sense, name)][k] for k in GAINS}
        results.append(entry)
    return results


def _value(row: Row, metric: str) -> float:
    v = row.get(metric)
    return float(v) if v is not None and row["stop_reason"] == "completed" else float("inf")


def _as_dict(i: Interval) -> dict[str, float]:
    return dataclasses.asdict(i)


def _cell(d: dict[str, Any], fmt: str = ".3g") -> str:
    return Interval(**d).text(fmt)


def table(results: list[dict[str, Any]]) -> str:
    head = (
        "| plant | sensing | scheme | gains (kp, ki, k) | true mse [95 %] | × best PI [95 %] "
        "| near zero: true mse | near zero: × best PI [95 %] |\n"
        "|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for e in results:
        if e["mismatch"] != "exact":
            continue
        g = e["gains"]
        gains = f"{g['controller.kp']:g}, {g['controller.ki']:g}"
        if e["scheme"] != "PI":
            gains += f", {g['observer.gain']:g}"
        ratio = "1" if e["scheme"] == "PI" else _cell(e["true_mse_vs_pi"], ".2f")
        near = "1" if e["scheme"] == "PI" else _cell(e["near_zero_true_mse_vs_pi"], ".2f")
        lines.append(
            f"| {PLANTS[e['plant']]} | {e['sensing']} | {e['scheme']} | {gains} "
            f"| {_cell(e['true_mse'])} | {ratio} | {e['near_zero_true_mse']['mean']:.3g} "
            f"| {near} |"
        )
    return "\n".join(lines)


def mismatch_table(results: list[dict[str, Any]], labels: list[str]) -> str:
    head = "| plant | sensing | " + " | ".join(labels) + " |\n|---|---|" + "---|" * len(labels)
    lines = [head]
    cells: dict[tuple[str, str], dict[str, str]] = {}
    for e in results:
        if e["scheme"] == "PI":
            continue
        cells.setdefault((e["plant"], e["sensing"]), {})[e["mismatch"]] = _cell(
            e["true_mse_vs_pi"], ".2f"
        )
    for (plant, sense), row in cells.items():
        lines.append(
            f"| {PLANTS[plant]} | {sense} | " + " | ".join(row.get(x, "-") for x in labels) + " |"
        )
    return "\n".join(lines)


def figure(results: list[dict[str, Any]], labels: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    senses = sorted({e["sensing"] for e in results}, key=lambda s: (s != "ideal", s))
    colours = dict(zip(senses, ("tab:blue", "tab:orange", "tab:red"), strict=False))
    x = range(len(labels))
    for ax, plant in zip(axes, PLANTS, strict=True):
        for sense in senses:
            obs = {
                e["mismatch"]: e["true_mse"]
                for e in results
                if e["plant"] == plant and e["sensing"] == sense and e["scheme"] != "PI"
            }
            pi = next(
                (
                    e["true_mse"]
                    for e in results
                    if e["plant"] == plant and e["sensing"] == sense and e["scheme"] == "PI"
                ),
                None,
            )
            ys = [obs[m]["mean"] if m in obs else float("nan") for m in labels]
            lo = [y - obs[m]["low"] if m in obs else 0.0 for m, y in zip(labels, ys, strict=True)]
            hi = [obs[m]["high"] - y if m in obs else 0.0 for m, y in zip(labels, ys, strict=True)]
            ax.errorbar(
                x,
                ys,
                yerr=[lo, hi],
                marker="o",
                capsize=3,
                color=colours[sense],
                label=f"PI + observer, {sense}",
            )
            if pi is not None:
                ax.axhline(
                    pi["mean"],
                    color=colours[sense],
                    linestyle="--",
                    linewidth=1,
                    label=f"best PI alone, {sense}",
                )
        ax.set_xticks(list(x), labels, rotation=20)
        ax.set_yscale("log")
        ax.set_title(PLANTS[plant])
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("true-velocity tracking mse (rad/s)²")
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Observer model mismatch against the best-tuned PI (8 seeds, 95 % intervals)")
    fig.tight_layout(rect=(0.0, 0.1, 1.0, 1.0))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/study"))
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--engine", choices=("local", "ray"), default="local")
    parser.add_argument("--figure", type=Path, default=Path("docs/study-mismatch.png"))
    parser.add_argument("--json", metavar="FILE", help="write the tables for the docs")
    args = parser.parse_args()
    engine = make_engine(args.engine, args.jobs, None)

    tune = plan(STUDIES / "compensation-tune.yaml")
    print(f"stage 1: {len(tune)} tuning runs", flush=True)
    tuned = sweep(tune, args.out / "tune", engine, resume=True, progress=main_progress)
    chosen = winners([r for r in tuned.rows if r["run_id"] in {p.run_id for p in tune}])
    edges = grid_edges(tune)
    at_edges: dict[tuple[str, str, str], list[str]] = {}
    for cell, setting in chosen.items():
        keys = GAINS if cell[2] != "PI" else GAINS[:2]  # PI alone has no observer gain
        at_edge = at_edges[cell] = [k for k in keys if setting[k] in edges[k]]
        note = f"  (at the grid's edge: {', '.join(at_edge)})" if at_edge else ""
        print(
            f"  {' / '.join(cell)}: kp {setting['controller.kp']:g}, "
            f"ki {setting['controller.ki']:g}, k {setting['observer.gain']:g}{note}"
        )

    runs, cell_of = evaluation_runs(chosen)
    print(f"stage 2: {len(runs)} evaluation runs", flush=True)
    done = sweep(runs, args.out / "evaluate", engine, resume=True, progress=main_progress)
    results = compare(done.rows, cell_of, chosen)
    labels = read_spec(STUDIES / "compensation-evaluate.yaml")["zip"][0]["mismatch"]
    text = table(results) + "\n\n" + mismatch_table(results, labels)
    print("\n" + text)
    (args.out / "table.md").write_text(text + "\n")
    (args.out / "study.json").write_text(
        json.dumps(
            {
                "winners": {
                    " / ".join(k): {**v, "at_grid_edge": at_edges[k]} for k, v in chosen.items()
                },
                "results": results,
            },
            indent=2,
        )
        + "\n"
    )
    (args.out / "evaluate.yaml").write_text(
        yaml.safe_dump(
            [{"run_id": r.run_id, "cell": list(cell_of[r.run_id]), "swept": r.swept} for r in runs],
            allow_unicode=True,
            sort_keys=False,
        )
    )
    figure(results, labels, args.figure)
    print(f"wrote {args.out / 'table.md'}, {args.out / 'study.json'}, {args.figure}")
    if args.json:
        from rtctl.app.provenance import write_figure

        data = {
            "results": results,
            "labels": labels,
            "at_grid_edge": {" / ".join(k): v for k, v in at_edges.items() if v},
        }
        print(f"wrote {write_figure(args.json, 'tools/study_compensation.py', data)}")


def render(data: dict[str, Any]) -> str:
    """The study's two tables as the docs show them (tools/render_docs.py)."""
    edges = "; ".join(f"{cell}: {', '.join(keys)}" for cell, keys in data["at_grid_edge"].items())
    return (
        table(data["results"])
        + "\n\nThe observer's ratio to the best PI, by mismatch:\n\n"
        + mismatch_table(data["results"], data["labels"])
        + (f"\n\nWinners at the grid's edge: {edges}." if edges else "")
    )


if __name__ == "__main__":
    main()
