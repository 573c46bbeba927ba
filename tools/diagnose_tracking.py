"""Which identified value an observer's tracking turns on: each drawn truth identified, then
the paper scenario run with the observer as identified and with one written value at a time
replaced by the truth's. A value whose swap alone brings the ratio to the exact observer's
is the one tracking needed more precisely than identify got it. Each truth's ratio is shown
per reference seed too, and over the first two seeds (the validation's) beside the one over
every seed: the closed loop near zero speed is sensitive, and two seeds' verdict is not
always every seed's.

Truths are drawn as tools/validate_identify.py draws them (same `--seed`, `--lugre`,
`--gms`); `--index` picks some of them (the draw's order, 0-based), and the swaps run only
where the observer as identified tracks worse than its target (1.5×, GMS 2×) unless
`--all`.

    python tools/diagnose_tracking.py --seed 2035 --lugre 30 --gms 0 --sensing 4096:model
        [--index 3 17] [--seeds 12] [--duration 20] [--jobs 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from rtctl.app.identify import identify
from rtctl.app.identify_sensitivity import TRACKING_TARGET, model_value
from rtctl.app.identify_validation import (
    Sensing,
    closed_loop_mse,
    draw_truths,
    exact_model,
    mse_ratio,
    rig_sets,
    swapped_names,
    with_truth,
)
from rtctl.config import load_config


def diagnose(
    index: int,
    truth: dict[str, Any],
    sensing: Sensing,
    seeds: int,
    duration_s: float,
    swap_all: bool,
) -> dict[str, Any]:
    kind = truth["kind"]
    rig = rig_sets(truth, sensing)
    row: dict[str, Any] = {"index": index, "kind": kind, "sensing": sensing.name, "swaps": {}}
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        result = identify(load_config(None, rig), kind, tmp, say=lambda s: None)
        written = result.written
        exact = closed_loop_mse(rig, kind, exact_model(truth), seeds, duration_s, tmp)
        ours = closed_loop_mse(rig, kind, written, seeds, duration_s, tmp)
        row["ratio"] = mse_ratio(ours, exact)
        row["per_seed"] = [a / b for a, b in zip(ours, exact, strict=True)]
        # the validation's own two seeds' ratio, beside the one over every seed here
        row["first_two"] = mse_ratio(ours[:2], exact[:2])
        row["uncertain"] = list(result.uncertain)
        row["observer_named"] = sorted(result.observer_named())
        if row["ratio"] <= TRACKING_TARGET[kind] and not swap_all:
            return row
        for name in swapped_names(truth, written):
            got, true = model_value(written, name), truth.get(name)
            error = float(got) / float(true) - 1.0 if got is not None and true is not None else None
            model = with_truth(written, truth, name)
            ratio = mse_ratio(closed_loop_mse(rig, kind, model, seeds, duration_s, tmp), exact)
            row["swaps"][name] = {"error": error, "ratio": ratio}
    return row


def format_row(row: dict[str, Any]) -> str:
    head = f"truth {row['index']:>2} ({row['kind']}, {row['sensing']}): {row['ratio']:.2f}×"
    per_seed = " ".join(f"{r:.2f}" for r in row["per_seed"])
    head += f" (the first two seeds {row['first_two']:.2f}×; each seed {per_seed})"
    if not row["swaps"]:
        return head
    parts = []
    for name, swap in sorted(row["swaps"].items(), key=lambda item: item[1]["ratio"]):
        error = "" if swap["error"] is None else f" {100 * swap['error']:+.1f} %"
        named = " (named uncertain)" if name in row["uncertain"] else ""
        if name in row["observer_named"]:
            named = " (named by the observer check)"
        parts.append(f"{name}{error} → {swap['ratio']:.2f}×{named}")
    return head + "; the truth's alone: " + ", ".join(parts)


def summarise(rows: list[dict[str, Any]]) -> str:
    """How many truths track within their target over every seed and over the first two
    (the validation's), how often the two verdicts agree; how many poor trackers one swap
    restores, and by which value."""
    within = [r["ratio"] <= TRACKING_TARGET[r["kind"]] for r in rows]
    within_two = [r["first_two"] <= TRACKING_TARGET[r["kind"]] for r in rows]
    agree = sum(a == b for a, b in zip(within, within_two, strict=True))
    restored: dict[str, int] = {}
    checked = 0  # of those restored, those whose restoring value the observer check named
    for r, fine in zip(rows, within, strict=True):
        best = min(r["swaps"].items(), key=lambda item: item[1]["ratio"], default=None)
        if not fine and best is not None and best[1]["ratio"] <= TRACKING_TARGET[r["kind"]]:
            restored[best[0]] = restored.get(best[0], 0) + 1
            checked += best[0] in r["observer_named"]
    median = statistics.median(r["ratio"] for r in rows) if rows else float("nan")
    seeds = len(rows[0]["per_seed"]) if rows else 0
    lines = [
        f"{len(rows)} truths, median ratio {median:.2f}× over {seeds} seeds; within target "
        f"{sum(within)} over every seed, {sum(within_two)} over the first two (the verdicts "
        f"agree on {agree}); one value's truth alone brings {sum(restored.values())} of the "
        f"{len(rows) - sum(within)} beyond it within it, the observer check having named "
        f"that value on {checked} of them"
    ]
    lines += [f"  {name}: {n}" for name, n in sorted(restored.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, required=True, help="the draw's seed")
    parser.add_argument("--lugre", type=int, default=30)
    parser.add_argument("--gms", type=int, default=15)
    parser.add_argument("--sensing", type=Sensing.parse, default=Sensing(4096, "model"))
    parser.add_argument("--index", type=int, nargs="*", help="the draw's truths to take")
    parser.add_argument("--seeds", type=int, default=12, help="closed-loop seeds a run")
    parser.add_argument("--duration", type=float, default=20.0, help="closed-loop seconds")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--all", action="store_true", help="swap on every truth")
    parser.add_argument("--json", type=Path, help="write the rows")
    args = parser.parse_args()
    truths = draw_truths(args.seed, args.lugre, args.gms)
    picked = args.index if args.index else range(len(truths))
    rows = []
    with ProcessPoolExecutor(args.jobs, mp_context=mp.get_context("spawn")) as pool:
        futures = [
            pool.submit(diagnose, i, truths[i], args.sensing, args.seeds, args.duration, args.all)
            for i in picked
        ]
        for future in futures:
            rows.append(future.result())
            print(format_row(rows[-1]), flush=True)
    print(summarise(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
