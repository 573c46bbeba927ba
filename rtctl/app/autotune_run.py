"""`rtctl autotune` from its arguments: the request (space, plant, draws) checked before any
run, the search, the winner judged on fresh seeds, `tuned.yaml`, `report/` and `--verify`."""

from __future__ import annotations

import argparse
import contextlib
import os
from pathlib import Path
from typing import Any

from rtctl.app import preflight
from rtctl.app.arguments import check_output_dir
from rtctl.app.autotune import TuneRequest, autotune, best_trial
from rtctl.app.autotune_plant import (
    Identification,
    friction_draws,
    read_identification,
    robust_mode,
    tuning_values,
)
from rtctl.app.autotune_report import candidates, judge, tuned_fragment, write_report
from rtctl.app.autotune_space import check_space, config_values, default_space, read_space
from rtctl.app.autotune_verify import format_verify, verify
from rtctl.app.sweep_engines import RayEngine, make_engine
from rtctl.config import RunConfig, load_config, parse_override
from rtctl.errors import RtctlError

TUNING_SEED0 = 501  # tuning seeds 501.., the judging seeds 901..: never the same reference
JUDGING_SEED0 = 901
DRAW_SEED = 7  # the friction draws of the search; the judging draws are drawn with 8
# Trials asked together, per worker: each batch starts the engine's workers afresh (about a
# second on two cores), so a batch of two a worker halves that cost against one a worker,
# and two runs a worker in flight keep them busy while the slowest finishes.
BATCH_PER_WORKER = 2
JUDGE_DRIFT_PCT = 20.0  # every candidate also judged with its friction ±this off the model


def build_request(
    args: argparse.Namespace,
) -> tuple[TuneRequest, RunConfig, dict[str, Any], Identification]:
    """The request, the rig's config, the user's own --set values, and the identification
    the config carries; every config a trial can make is checked at the space's bounds
    first."""
    layers = [Path(p) for p in (args.config or [])]
    user = dict(parse_override(s) for s in (args.set or []))
    config = preflight.check(load_config(args.config, list(args.set or [])))
    tuning = {**user, **tuning_values(config, args.duration)}
    space = read_space(Path(args.space)) if args.space else default_space(config)
    check_space(space, layers, tuning)
    mode = robust_mode(args.robust)
    ident = read_identification(layers)
    seeds = [TUNING_SEED0 + i for i in range(args.seeds)]
    draws, _ = friction_draws(config, mode, ident, len(seeds), DRAW_SEED)
    request = TuneRequest(
        layers=layers,
        base=tuning,
        space=space,
        trials=args.trials,
        seeds=seeds,
        draws=draws,
        batch=BATCH_PER_WORKER * (args.jobs or os.cpu_count() or 1),
        sampler_seed=args.seed,
        max_saturation=args.max_saturation,
        robust=mode != "none",
    )
    return request, config, user, ident


def main(args: argparse.Namespace) -> int:
    request, config, user, ident = build_request(args)
    jobs = args.jobs or os.cpu_count() or 1
    engine = make_engine(args.engine, jobs, args.address)
    out = check_output_dir(Path(args.out))
    print(
        f"autotune: {request.trials} trials × {len(request.seeds)} runs of "
        f"{args.duration:g} s on {jobs} {engine.name} worker(s); space "
        f"{', '.join(request.space.names())}; robust {args.robust}; identification: "
        f"{ident.source}"
    )
    session = engine.session() if isinstance(engine, RayEngine) else contextlib.nullcontext()
    with session:  # Ray joined once, not once a batch
        records = autotune(request, out, engine, args.resume)
        best = best_trial(records)
        if best is None:
            raise RtctlError("autotune: no trial was feasible (see report/history.csv)")
        fresh = [JUDGING_SEED0 + i for i in range(args.judge_seeds)]
        drawn, _ = friction_draws(config, JUDGE_DRIFT_PCT, ident, len(fresh), DRAW_SEED + 1)
        judged = judge(request, candidates(config, best), fresh, drawn, out / "judged", engine)
    tuned = out / "tuned.yaml"
    tuned.write_text(tuned_fragment(config, records, judged, ident.source))
    print(f"wrote {tuned} (use it with --config {tuned} after the rig's config)")
    for path in write_report(out / "report", request, records, judged):
        print(f"wrote {path}")
    print((out / "report" / "summary.txt").read_text(), end="")
    if args.verify:
        segments = verify(
            request.layers,
            user,
            request.base,
            config_values(best.params),
            args.verify_seconds,
            out / "verify",
        )
        print(format_verify(segments))
    return 0
