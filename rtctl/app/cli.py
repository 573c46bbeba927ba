"""The `rtctl` command: run, paper."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from rtctl.config import RunConfig, load_config
from rtctl.errors import ConfigError, ConfigFileError, RtctlError


def _config_from_args(args: argparse.Namespace) -> RunConfig:
    overrides = list(args.set or [])
    if getattr(args, "duration", None) is not None:
        overrides.append(f"duration_s={args.duration}")
    if getattr(args, "rerun", None) is not None:
        overrides.append(f"log.rerun={args.rerun}")
    return load_config(args.config, overrides)


def cmd_run(args: argparse.Namespace) -> int:
    from rtctl.app.run import default_out_path, execute

    config = _config_from_args(args)
    out = (
        Path(args.out)
        if args.out
        else (Path(config.log.out) if config.log.out else default_out_path())
    )
    result = execute(config, out)
    for line in result.realtime_report:
        print(f"realtime: {line}")
    print(f"wrote {out}")
    print(result.summary())
    if result.rerun_url:
        print(
            f"rerun: serving on 127.0.0.1; view with `rerun {result.rerun_url}` "
            f"(the server keeps running; pid {getattr(result.rerun_server, 'pid', '?')})"
        )
    if result.recorder and result.recorder.rerun_dropped:
        print(
            f"rerun: {result.recorder.rerun_dropped} rows not streamed (viewer too slow or "
            "gone); the MCAP file has them all"
        )
    if config.clock == "realtime":
        print(result.timing())
    failure = result.recorder.failure if result.recorder else None
    if failure:
        print(f"rtctl: {failure}; the file keeps what was written before", file=sys.stderr)
    if result.stats.safe_stop:
        print(f"rtctl: safe stop: {result.stats.stop_reason}", file=sys.stderr)
        return 1
    if result.interrupted:
        print(f"rtctl: {result.stats.stop_reason}", file=sys.stderr)
        return 0
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    from rtctl.app.paper import run_paper

    return run_paper(
        seeds=args.seeds,
        duration_s=args.duration,
        out_dir=Path(args.out),
        jobs=args.jobs,
        first_seed=args.first_seed,
    )


def cmd_bench(args: argparse.Namespace) -> int:
    from rtctl.app.bench import run_bench

    run_bench(args.seconds, args.repeats, Path(args.json), with_stress=not args.no_stress)
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    import json

    from rtctl.offline.analyze import analyze, format_rows

    paths = [Path(p) for p in args.runs]
    for p in paths:
        if not p.is_file():
            print(f"rtctl: analyze: no such file {p}", file=sys.stderr)
            return 2
    try:
        results = [analyze(p, args.t_from, args.t_to) for p in paths]
    except ValueError as exc:
        print(f"rtctl: analyze: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results if len(results) > 1 else results[0], indent=2))
    else:
        print(format_rows(results))
    if args.plot:
        from rtctl.offline.plots import plot_comparison, plot_run

        out = Path(args.plot)
        written = [plot_run(p, out, args.t_from, args.t_to) for p in paths]
        if len(paths) > 1:
            written.append(plot_comparison(paths, results, out, args.t_from, args.t_to))
        for w in written:
            print(f"wrote {w}", file=sys.stderr if args.json else sys.stdout)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from rtctl.telemetry.rerun_stream import DEFAULT_SERVE_PORT, parse_mode, replay, start_server

    try:
        kind, arg = parse_mode(args.rerun)
    except ValueError as exc:
        print(f"rtctl: {exc}", file=sys.stderr)
        return 2
    if not Path(args.run).is_file():
        print(f"rtctl: replay: no such file {args.run}", file=sys.stderr)
        return 2
    mode = args.rerun
    if kind == "serve":
        try:
            proc, url = start_server(int(arg) if arg else DEFAULT_SERVE_PORT)
        except RuntimeError as exc:
            print(f"rtctl: {exc}", file=sys.stderr)
            return 1
        print(f"rerun: serving on 127.0.0.1; view with `rerun {url}` (pid {proc.pid})")
        mode = f"connect:{url}"
    counts = replay(Path(args.run), mode)
    print(f"replayed {counts['cycles']} cycles and {counts['events']} events to {mode}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from rtctl.offline.export import export_can

    try:
        n = export_can(Path(args.run), Path(args.can))
    except (ValueError, OSError) as exc:
        print(f"rtctl: export: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {n} frames to {args.can}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rtctl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run the loop (the simulated rig by default)")
    run.add_argument("--config", help="YAML config (default: the embedded sim scenario)")
    run.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set observer.kind=gms",
    )
    run.add_argument("--duration", type=float, help="seconds to run (sets duration_s)")
    run.add_argument("--out", help="MCAP file to write (default runs/rtctl-<time>.mcap)")
    run.add_argument(
        "--rerun",
        metavar="MODE",
        help="live view: off | spawn | connect[:URL] | save:PATH.rrd | serve[:PORT]",
    )
    run.set_defaults(func=cmd_run)

    paper = sub.add_parser("paper", help="reproduce the paper's Table II over several seeds")
    paper.add_argument("--seeds", type=int, default=4)
    paper.add_argument("--first-seed", type=int, default=1)
    paper.add_argument("--duration", type=float, default=300.0)
    paper.add_argument("--out", default="runs/paper")
    paper.add_argument("--jobs", type=int, default=0, help="worker processes (0: one per core)")
    paper.set_defaults(func=cmd_paper)

    bench = sub.add_parser("bench", help="timing and speed figures, side by side with cyclictest")
    bench.add_argument("--seconds", type=float, default=60.0, help="length of each latency run")
    bench.add_argument("--repeats", type=int, default=3, help="repeats of the lockstep runs")
    bench.add_argument("--json", default="bench.json", help="where to write the figures")
    bench.add_argument("--no-stress", action="store_true", help="skip the rows under load")
    bench.set_defaults(func=cmd_bench)

    ana = sub.add_parser("analyze", help="figures of one or many runs from their MCAP files")
    ana.add_argument("runs", nargs="+", metavar="RUN.mcap")
    ana.add_argument("--json", action="store_true", help="print the figures as JSON")
    ana.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    ana.add_argument("--from", dest="t_from", type=float, metavar="S", help="window start, s")
    ana.add_argument("--to", dest="t_to", type=float, metavar="S", help="window end, s")
    ana.set_defaults(func=cmd_analyze)

    rep = sub.add_parser("replay", help="show a recorded run in Rerun, as it looked live")
    rep.add_argument("run", metavar="RUN.mcap")
    rep.add_argument(
        "--rerun",
        default="spawn",
        metavar="MODE",
        help="spawn (default) | connect[:URL] | save:PATH.rrd | serve[:PORT]",
    )
    rep.set_defaults(func=cmd_replay)

    exp = sub.add_parser("export", help="a run's CAN frames as .asc, .blf, .log, ...")
    exp.add_argument("run", metavar="RUN.mcap")
    exp.add_argument(
        "--can", required=True, metavar="OUT", help="the file; its suffix picks python-can's writer"
    )
    exp.set_defaults(func=cmd_export)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
    except (ConfigError, ConfigFileError) as exc:
        print(f"rtctl: {exc}", file=sys.stderr)
        return 2
    except RtctlError as exc:
        print(f"rtctl: {exc}", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
