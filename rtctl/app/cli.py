"""The `rtctl` command line: one parser, a subcommand each (what each does is
rtctl.app.commands'), and one-line errors with exit status 2 for bad input."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from rtctl import native
from rtctl.app import commands
from rtctl.app.arguments import ArgumentError, OneLineParser, number, refuse, rerun_mode
from rtctl.config.rerun_mode import Spawn
from rtctl.errors import ConfigError, ConfigFileError, RtctlError


def _config_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        action="append",
        metavar="FILE",
        help="YAML config (default: the embedded sim scenario); repeat to layer files, "
        "later keys win (e.g. --config config/rig.yaml --config identified.yaml)",
    )
    parser.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set observer.kind=gms",
    )


def _add_run(sub: Any) -> None:
    positive = number(float, gt=0.0)
    run = sub.add_parser("run", help="run the loop (the simulated rig by default)")
    _config_arguments(run)
    run.add_argument("--duration", type=positive, help="seconds to run (sets duration_s)")
    run.add_argument("--out", help="MCAP file to write (default runs/rtctl-<time>.mcap)")
    run.add_argument(
        "--rerun",
        type=rerun_mode,
        metavar="MODE",
        help="live view: off | spawn | connect[:URL] | save:PATH.rrd | serve[:PORT]",
    )
    run.add_argument(
        "--control",
        metavar="PATH|off",
        help="the Unix socket `rtctl tune` talks to (default: one per run under "
        "$XDG_RUNTIME_DIR/rtctl-UID or the temp folder); off: take no live changes",
    )
    run.set_defaults(func=commands.cmd_run)


def _add_check(sub: Any) -> None:
    check = sub.add_parser("check", help="the bring-up checklist: bus, servo, amplifier, wiring")
    _config_arguments(check)
    check.set_defaults(func=commands.cmd_check)


def _add_sim_rig(sub: Any) -> None:
    rig = sub.add_parser(
        "sim-rig", help="the simulated rig as its own process on a shared bus (socketcan, ...)"
    )
    _config_arguments(rig)
    rig.add_argument(
        "--duration", type=number(float, gt=0.0), help="seconds to serve (default: until Ctrl-C)"
    )
    rig.set_defaults(func=commands.cmd_sim_rig)


def _add_identify(sub: Any) -> None:
    ident = sub.add_parser("identify", help="the rig's friction model from experiments")
    _config_arguments(ident)
    ident.add_argument("--model", choices=("stribeck", "lugre", "gms"), default="lugre")
    ident.add_argument("--out", metavar="FILE.yaml", help="the config fragment to write")
    ident.add_argument("--report", metavar="DIR", help="figures and a JSON of every figure")
    ident.add_argument(
        "--runs", default="runs/identify", metavar="DIR", help="where the experiments' MCAPs go"
    )
    ident.set_defaults(func=commands.cmd_identify)


def _add_sweep(sub: Any) -> None:
    sw = sub.add_parser("sweep", help="many runs from a spec, one row each in a parquet table")
    sw.add_argument("spec", metavar="SPEC.yaml")
    sw.add_argument("--jobs", type=number(int, ge=0), default=0, help="workers (0: one per core)")
    sw.add_argument(
        "--engine", choices=("local", "ray"), default="local", help="worker processes or Ray"
    )
    sw.add_argument(
        "--address", metavar="ADDR", help="a Ray cluster to join: auto or ray://HOST:PORT"
    )
    sw.add_argument("--out", default="runs/sweep", metavar="DIR")
    sw.add_argument("--resume", action="store_true", help="skip the runs already in the table")
    sw.set_defaults(func=commands.cmd_sweep)


def _add_autotune(sub: Any) -> None:
    positive = number(float, gt=0.0)
    tune = sub.add_parser(
        "autotune", help="the settings that win on the identified rig, searched in simulation"
    )
    _config_arguments(tune)
    tune.add_argument("--space", metavar="FILE.yaml", help="the settings to search and ranges")
    tune.add_argument("--trials", type=number(int, ge=1), default=100, help="trials (>= 1)")
    tune.add_argument("--seeds", type=number(int, ge=1), default=2, help="runs a trial (>= 1)")
    tune.add_argument(
        "--robust",
        default="20",
        metavar="none|intervals|PCT",
        help="draw each run's friction from identify's intervals, or ±PCT %% (default 20)",
    )
    tune.add_argument("--duration", type=positive, default=20.0, help="seconds a run")
    tune.add_argument("--seed", type=number(int, ge=0), default=1, help="the sampler's seed")
    tune.add_argument(
        "--max-saturation",
        type=number(float, ge=0.0),
        default=0.01,
        help="share of cycles at the output limit beyond which a trial is infeasible",
    )
    tune.add_argument(
        "--judge-seeds", type=number(int, ge=2), default=8, help="fresh seeds for the winner"
    )
    tune.add_argument(
        "--engine", choices=("local", "ray"), default="local", help="worker processes or Ray"
    )
    tune.add_argument("--address", metavar="ADDR", help="a Ray cluster to join")
    tune.add_argument("--jobs", type=number(int, ge=0), default=0, help="workers (0: per core)")
    tune.add_argument("--out", default="runs/autotune", metavar="DIR")
    tune.add_argument("--resume", action="store_true", help="continue the study in DIR")
    tune.add_argument(
        "--verify",
        action="store_true",
        help="run the current settings, then the winner, on the configured backend",
    )
    tune.add_argument(
        "--verify-seconds", type=positive, default=10.0, help="seconds a verify segment"
    )
    tune.set_defaults(func=commands.cmd_autotune)


def _add_tune(sub: Any) -> None:
    tune = sub.add_parser("tune", help="change settings of a running run at its next cycle")
    tune.add_argument("changes", nargs="+", metavar="KEY=VALUE", help="e.g. controller.kp=8")
    tune.add_argument("--control", metavar="PATH", help="the run's socket (default: the only one)")
    tune.set_defaults(func=commands.cmd_tune)


def _add_paper(sub: Any) -> None:
    positive = number(float, gt=0.0)
    paper = sub.add_parser("paper", help="reproduce the paper's Table II over several seeds")
    paper.add_argument("--seeds", type=number(int, ge=1), default=4, help="seeds to run (>= 1)")
    paper.add_argument("--first-seed", type=number(int, ge=0), default=1)
    paper.add_argument("--duration", type=positive, default=300.0, help="seconds a run (> 0)")
    paper.add_argument("--out", default="runs/paper", help="folder for the MCAPs and summary")
    paper.add_argument(
        "--jobs", type=number(int, ge=0), default=0, help="worker processes (0: one per core)"
    )
    paper.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a config key for every run, e.g. --set protocol=cia402 (repeatable)",
    )
    paper.add_argument("--json", metavar="FILE", help="also write Table II as a docs figure")
    paper.set_defaults(func=commands.cmd_paper)


def _add_bench(sub: Any) -> None:
    bench = sub.add_parser("bench", help="timing and speed figures, side by side with cyclictest")
    bench.add_argument(
        "--seconds", type=number(float, ge=1.0), default=60.0, help="each latency run (>= 1 s)"
    )
    bench.add_argument(
        "--repeats", type=number(int, ge=1), default=3, help="repeats of the lockstep runs"
    )
    bench.add_argument("--json", default="bench.json", help="where to write the figures")
    bench.add_argument("--no-stress", action="store_true", help="skip the rows under load")
    bench.set_defaults(func=commands.cmd_bench)


def _add_analyze(sub: Any) -> None:
    seconds = number(float, ge=0.0)
    ana = sub.add_parser("analyze", help="figures of one or many runs from their MCAP files")
    ana.add_argument("runs", nargs="+", metavar="RUN.mcap")
    ana.add_argument("--json", action="store_true", help="print the figures as JSON")
    ana.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    ana.add_argument("--from", dest="t_from", type=seconds, metavar="S", help="window start, s")
    ana.add_argument("--to", dest="t_to", type=seconds, metavar="S", help="window end, s")
    ana.set_defaults(func=commands.cmd_analyze)


def _add_replay(sub: Any) -> None:
    rep = sub.add_parser("replay", help="show a recorded run in Rerun, as it looked live")
    rep.add_argument("run", metavar="RUN.mcap")
    rep.add_argument(
        "--rerun",
        default=Spawn(),
        type=rerun_mode,
        metavar="MODE",
        help="spawn (default) | connect[:URL] | save:PATH.rrd | serve[:PORT]",
    )
    rep.set_defaults(func=commands.cmd_replay)


def _add_export(sub: Any) -> None:
    exp = sub.add_parser("export", help="a run's CAN frames (.asc, .blf, ...) or signals")
    exp.add_argument("run", metavar="RUN.mcap")
    exp.add_argument(
        "--can", metavar="OUT", help="the CAN frames; the suffix picks python-can's writer"
    )
    exp.add_argument("--signals", metavar="OUT", help="one row a cycle, to OUT.parquet or OUT.csv")
    exp.set_defaults(func=commands.cmd_export)


SUBCOMMANDS = (
    _add_run,
    _add_check,
    _add_sim_rig,
    _add_identify,
    _add_sweep,
    _add_autotune,
    _add_tune,
    _add_paper,
    _add_bench,
    _add_analyze,
    _add_replay,
    _add_export,
)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="rtctl",
        description="The `rtctl` command: run, tune, check, sim-rig, identify, sweep, autotune, "
        "paper, bench, analyze, replay, export.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        native.check_fresh()
        code: int = args.func(args)
    except (ConfigError, ConfigFileError) as exc:
        print(f"rtctl: {exc}", file=sys.stderr)
        return 2
    except ArgumentError as exc:
        return refuse(args.command, str(exc))
    except RtctlError as exc:
        print(f"rtctl: {exc}", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
