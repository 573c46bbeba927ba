"""`rtctl identify` over many truths drawn at random: per sensing, each parameter's error
distribution, the 95 % intervals' coverage and the identified observer's tracking.

Truths are drawn from the ranges rtctl.app.identify_validation states, with `--seed`; each is
identified at every `--sensing` (COUNTS:ESTIMATOR) and closed-loop checked on the paper
scenario, the observer exact and as identified. Cases run in parallel worker processes.

    python tools/validate_identify.py --seed 2027 [--lugre 30] [--gms 15]
        [--sensing 65536:pll 4096:model 1024:model] [--jobs 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rtctl.app.identify_validation import (
    SCORED,
    Case,
    Sensing,
    draw_truths,
    format_summary,
    summary,
    validate,
)


def render(data: dict[str, Any]) -> str:
    """The docs' figure: the summary as text, the draw named."""
    return (
        f"{data['lugre']} LuGre and {data['gms']} GMS truths drawn with seed {data['seed']}; "
        f"{data['seeds']} closed-loop seeds of {data['duration_s']:g} s each; "
        f"{data['wall_s']:.0f} s wall on {data['jobs']} workers.\n\n```\n"
        + format_summary(data["summary"])
        + "\n```"
    )


def _within(row: dict[str, Any], name: str) -> str:
    """A value's share within in the issue's terms, and where flags count (1 024 counts) the
    share within the tolerance alone beside it."""
    if name not in row:
        return "–"
    p = row[name]
    shown = f"{100 * p['within']:.0f} %"
    alone = p["within_tolerance"]
    return shown if alone == p["within"] else f"{shown} ({100 * alone:.0f} %)"


def _checked(row: dict[str, Any]) -> str:
    """The observer check's column: misses it named a value on, of the misses, and the
    share of the truths within on which it named one too (absent from older figures)."""
    if "tracking_misses" not in row:
        return "–"
    misses = row["tracking_misses"]
    named = round(row["misses_checked_named"] * misses) if misses else 0
    rest = row["within_checked_named"]
    return f"{named} of {misses}; {'–' if math.isnan(rest) else f'{100 * rest:.0f} %'}"


def render_table(data: dict[str, Any]) -> str:
    """The README's view: per sensing and model, every kind of contact together."""
    rows = [r for r in data["summary"] if r["variant"] == "all"]
    cases = data["cases"]
    lines = [
        f"{data['lugre']} LuGre and {data['gms']} GMS truths drawn with seed {data['seed']} "
        "(a third each the paper's curve, differing by direction, another Stribeck exponent); "
        "the share within tolerance (Fc, Fs, σ2 3 %, vs 15 %; at 1 024 counts twice, or "
        "the value said not determined, in brackets the share within twice alone), the 95 % "
        "intervals' coverage over every (truth, parameter), and the "
        "identified observer's tracking within 1.5× (GMS 2×) of the exact one's over "
        f"{data['seeds']} closed-loop seeds of {data['duration_s']:g} s (in brackets: "
        "within, or the report names a value uncertain); the observer check: the truths "
        "beyond it on which it named a value, and the share of those within on which it did; "
        "flagged: "
        "truths with Fc, Fs, vs or σ2 said not determined; failed: identify refused, saying why; "
        f"{data['wall_s'] / 60:.0f} minutes on {data['jobs']} workers:",
        "",
        "| sensing | model | truths | Fc | Fs | vs | σ2 | coverage | narrow misses "
        "| tracking | observer check | flagged | failed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        group = [
            c
            for c in cases
            if c["sensing"] == r["sensing"] and c["truth"]["kind"] == r["model"] and not c["error"]
        ]
        pairs = [
            lo <= float(c["truth"][n]) <= hi for c in group for n, (lo, hi) in c["interval"].items()
        ]
        coverage = sum(pairs) / len(pairs) if pairs else float("nan")
        misses = sum(r[n]["narrow_misses"] for n in SCORED if n in r)
        within = " | ".join(_within(r, n) for n in ("fc", "fs", "vs", "sigma2"))
        lines.append(
            f"| {r['sensing']} | {r['model']} | {r['truths']} | {within} | {100 * coverage:.0f} % "
            f"| {misses} | {100 * r['tracking_within']:.0f} % "
            f"({100 * r['tracking_within_or_named']:.0f} %) | {_checked(r)} "
            f"| {r['not_determined']} "
            f"| {r['failed']} |"
        )
    return "\n".join(lines)


def main() -> None:
    from rtctl.app.provenance import stamp, write_figure

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, required=True, help="the draw's seed")
    parser.add_argument("--lugre", type=int, default=30)
    parser.add_argument("--gms", type=int, default=15)
    parser.add_argument(
        "--sensing",
        type=Sensing.parse,
        nargs="+",
        default=[Sensing(65536, "pll"), Sensing(4096, "model"), Sensing(1024, "model")],
    )
    # Four: near zero speed one seed's ratio may be 16× and the next's 0.9× on the same
    # model (tools/diagnose_tracking.py); over two seeds a truth's verdict against its target
    # differed from twelve seeds' on 8 % of development truths, over four on 4 %.
    parser.add_argument("--seeds", type=int, default=4, help="closed-loop seeds a case")
    parser.add_argument("--duration", type=float, default=40.0, help="closed-loop seconds")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="write the figure for the docs")
    parser.add_argument(
        "--cases", type=Path, help="append each case as a JSON line as it ends (kept on a crash)"
    )
    args = parser.parse_args()
    started = stamp()  # what ran is the checkout as it was now, not at the end
    sensings: list[Sensing] = args.sensing
    truths = draw_truths(args.seed, args.lugre, args.gms)
    t0 = time.perf_counter()
    cases: list[Case] = []
    with ProcessPoolExecutor(args.jobs, mp_context=mp.get_context("spawn")) as pool:
        futures = [
            pool.submit(validate, truth, sensing, args.seeds, args.duration)
            for truth in truths
            for sensing in sensings
        ]
        for i, future in enumerate(as_completed(futures), 1):
            case = future.result()
            cases.append(case)
            if args.cases:
                with args.cases.open("a") as out:
                    out.write(json.dumps(asdict(case), default=float) + "\n")
            errors = [
                f"{n} {100 * case.relative_error(n):+.1f} %" + ("" if case.covered(n) else " out")
                for n in case.estimate
            ]
            flags = f"{case.path}{'' if case.determined else ', NOT DETERMINED'}"
            flags += f", {'/'.join(case.asymmetric)} by direction" if case.asymmetric else ""
            flags += f", uncertain {'/'.join(case.uncertain)}" if case.uncertain else ""
            if case.observer_named:
                flags += f" (for the observer: {'/'.join(case.observer_named)})"
            said = case.error or (
                ", ".join(errors)
                + f"; {flags}; tracking {case.tracking_ratio:.2f}×, {case.wall_s:.0f} s"
            )
            print(f"[{i}/{len(futures)}] {case.sensing} {case.truth['kind']}: {said}", flush=True)
    data = {
        "seed": args.seed,
        "lugre": args.lugre,
        "gms": args.gms,
        "seeds": args.seeds,
        "duration_s": args.duration,
        "jobs": args.jobs,
        "wall_s": time.perf_counter() - t0,
        "summary": summary(cases),
        "cases": [asdict(c) for c in cases],
    }
    print()
    print(render(data))
    if args.json:
        print(
            f"wrote {write_figure(args.json, 'tools/validate_identify.py', data, started=started)}"
        )


if __name__ == "__main__":
    main()
