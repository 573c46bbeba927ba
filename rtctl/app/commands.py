"""What each `rtctl` subcommand does, given its parsed arguments: the exit status. The parser
is rtctl.app.cli's."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from rtctl.app import preflight
from rtctl.app.arguments import (
    check_mcap_file,
    check_output_dir,
    check_output_file,
    refuse,
)
from rtctl.config import RunConfig, load_config
from rtctl.config.rerun_mode import mode_text


def _config_from_args(args: argparse.Namespace) -> RunConfig:
    overrides = list(args.set or [])
    if getattr(args, "duration", None) is not None:
        overrides.append(f"duration_s={args.duration}")
    if getattr(args, "rerun", None) is not None:
        overrides.append(f"log.rerun={mode_text(args.rerun)}")
    return preflight.check(load_config(args.config, overrides))


def cmd_run(args: argparse.Namespace) -> int:
    from rtctl.app.control import default_path
    from rtctl.app.run import default_out_path, execute

    config = _config_from_args(args)
    out = check_output_file(
        Path(args.out)
        if args.out
        else (Path(config.log.out) if config.log.out else default_out_path())
    )
    control = None if args.control == "off" else Path(args.control or default_path())
    result = execute(
        config,
        out,
        control=control,
        on_control=lambda path: print(f"control: listening on {path} (rtctl tune KEY=VALUE)"),
    )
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


def cmd_check(args: argparse.Namespace) -> int:
    from rtctl.app.check import FAIL, run_checks

    config = _config_from_args(args)
    print(f"rtctl check: {config.backend} backend, {config.can.interface} {config.can.channel}")
    lines = run_checks(config)
    for line in lines:
        print(line.text())
    failed = [line.name for line in lines if line.outcome == FAIL]
    if failed:
        print(f"rtctl: check: {len(failed)} failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    print("all checks passed")
    return 0


def cmd_sim_rig(args: argparse.Namespace) -> int:
    from rtctl.app.sim_rig import run_sim_rig

    return run_sim_rig(_config_from_args(args), args.duration)


def cmd_identify(args: argparse.Namespace) -> int:
    from rtctl.app.identify import fragment, identify
    from rtctl.app.identify_report import report

    config = _config_from_args(args)
    out = check_output_file(Path(args.out)) if args.out else None
    folder = Path(args.runs)
    result = identify(config, args.model, folder)
    s = result.static
    print(f"identified ({result.wall_seconds:.1f} s wall, {result.rig_seconds:.0f} s rig time):")
    for name in ("fc", "fs", "vs", "sigma2"):
        lo, hi = s.interval[name]
        print(f"  {name:<7}{getattr(s, name):>12.5g}   95 % [{lo:.5g}, {hi:.5g}]")
    for name, value in result.breakaway.items():
        print(f"  {name}: command {value:+.4g} when it moved")
    pre = result.presliding
    print(
        f"  presliding: {pre.counts_peak_to_peak} counts peak to peak, stiffness "
        f"{pre.stiffness:.4g} [{pre.interval[0]:.4g}, {pre.interval[1]:.4g}]"
    )
    for name, note in result.notes.items():
        if name not in ("fc", "fs", "vs", "sigma2"):
            print(f"  {name}: {note}")
    for name, why in result.uncertain.items():
        print(f"  UNCERTAIN {name}: {why}")
    text = fragment(config, result)
    if out is not None:
        out.write_text(text)
        print(f"wrote {out} (use it with --config {out} after the rig's config)")
    else:
        print(text)
    if args.report:
        for path in report(result, check_output_dir(Path(args.report))):
            print(f"wrote {path}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from rtctl.app.sweep import main_progress, plan, summary, sweep
    from rtctl.app.sweep_engines import make_engine

    spec = Path(args.spec)
    runs = plan(spec)  # every run validated before the first starts
    jobs = args.jobs or os.cpu_count() or 1
    engine = make_engine(args.engine, jobs, args.address)  # before the output folder exists
    out = check_output_dir(Path(args.out))
    where = f" at {args.address}" if args.address else ""
    print(
        f"sweep {spec}: {len(runs)} runs on {jobs} {engine.name} worker(s){where}; "
        f"results in {out}/results.parquet"
    )
    outcome = sweep(runs, out, engine, args.resume, main_progress)
    rate = outcome.ran / outcome.wall_s if outcome.wall_s else 0.0
    print(
        f"\n{outcome.ran} run, {outcome.skipped} already in the table, {outcome.failed} failed, "
        f"{outcome.wall_s:.1f} s ({rate:.2f} runs/s)"
    )
    swept = sorted({k for r in runs for k in r.swept})
    print(summary(outcome.rows, swept))
    return 1 if outcome.failed else 0


def cmd_autotune(args: argparse.Namespace) -> int:
    from rtctl.app.autotune_run import main

    return main(args)


def cmd_tune(args: argparse.Namespace) -> int:
    from rtctl.app.control import ControlClient, find_socket
    from rtctl.config import parse_override

    assignments = dict(parse_override(item) for item in args.changes)
    path = find_socket(Path(args.control) if args.control else None)
    with ControlClient(path) as client:
        reply = client.send(assignments)
    if not reply.get("ok"):
        print(f"rtctl: tune: {reply.get('error')}", file=sys.stderr)
        return 2 if reply.get("config") else 1
    keys = ", ".join(f"{k}={v!r}" for k, v in assignments.items())
    print(f"applied {keys} at cycle {reply['cycle']} (t = {reply['t']:.3f} s)")
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    from rtctl.app.paper import run_paper
    from rtctl.config.loading import parse_override

    sets = dict(parse_override(text) for text in args.set)
    return run_paper(
        seeds=args.seeds,
        duration_s=args.duration,
        out_dir=check_output_dir(Path(args.out)),
        jobs=args.jobs,
        first_seed=args.first_seed,
        figure=check_output_file(Path(args.json)) if args.json else None,
        sets=sets,
    )


def cmd_bench(args: argparse.Namespace) -> int:
    from rtctl.app.bench import run_bench

    out = check_output_file(Path(args.json))
    run_bench(args.seconds, args.repeats, out, with_stress=not args.no_stress)
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    import json

    from rtctl.offline.analyze import analyze, format_frames, format_rows, format_segments

    paths = [check_mcap_file(Path(p)) for p in args.runs]
    if args.t_from is not None and args.t_to is not None and not args.t_from < args.t_to:
        return refuse("analyze", f"--from {args.t_from:g} must be before --to {args.t_to:g}")
    plot_dir = check_output_dir(Path(args.plot)) if args.plot else None
    try:
        results = [analyze(p, args.t_from, args.t_to) for p in paths]
    except ValueError as exc:
        print(f"rtctl: analyze: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results if len(results) > 1 else results[0], indent=2))
    else:
        print(format_rows(results))
        for result in results:
            print(format_frames(result))
            if "segments" in result:
                print(f"\n{Path(result['file']).name}: settings changed while running")
                print(format_segments(result))
    if plot_dir is not None:
        from rtctl.offline.plots import plot_comparison, plot_run

        out = plot_dir
        written = [plot_run(p, out, args.t_from, args.t_to) for p in paths]
        if len(paths) > 1:
            written.append(plot_comparison(paths, results, out, args.t_from, args.t_to))
        for w in written:
            print(f"wrote {w}", file=sys.stderr if args.json else sys.stdout)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from rtctl.telemetry.rerun_stream import replay, serve_on_loopback

    check_mcap_file(Path(args.run))
    mode, server, url = serve_on_loopback(args.rerun)
    if server is not None:
        print(f"rerun: serving on 127.0.0.1; view with `rerun {url}` (pid {server.pid})")
    counts = replay(Path(args.run), mode)
    print(f"replayed {counts['cycles']} cycles and {counts['events']} events to {mode_text(mode)}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from can.io.logger import MESSAGE_WRITERS  # the formats python-can writes, by suffix

    from rtctl.offline.export import describe_counts, export_can

    run = check_mcap_file(Path(args.run))
    if args.signals:
        from rtctl.offline.runs import export_signals

        target = Path(args.signals)
        if target.suffix.lower() not in (".parquet", ".csv"):
            return refuse(
                "export", f"--signals: expected a file ending .parquet or .csv, found {target}"
            )
        check_output_file(target)
        print(f"wrote {export_signals(run, target)} cycles to {target}")
        if not args.can:
            return 0
    if not args.can:
        return refuse("export", "expected --can OUT or --signals OUT (or both)")
    out = Path(args.can)
    if out.suffix.lower() not in MESSAGE_WRITERS:
        formats = " | ".join(MESSAGE_WRITERS)
        return refuse("export", f"--can: expected a file ending {formats}, found {out}")
    check_output_file(out)
    try:
        counts = export_can(run, out)
    except (ValueError, OSError) as exc:
        print(f"rtctl: export: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {sum(counts.values())} frames to {args.can}: {describe_counts(run, counts)}")
    return 0
