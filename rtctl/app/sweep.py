"""`rtctl sweep SPEC.yaml`: many runs from one spec, one row each in `DIR/results.parquet`.

A spec is YAML:

    base: ../config/rig.yaml        # a config file or a list, layered; relative to the spec
    set: {duration_s: 100}          # dotted keys to values, for every run
    grid:                           # dotted keys to lists, crossed
      controller.kp: [4, 8, 16]
      observer.kind: [none, lugre]
    zip:                            # groups varied together (each group's lists equal length)
      - {controller.kp: [20, 40], controller.ki: [400, 1600]}
    seeds: 4                        # reference.seed 1..4, or a list
    keep_mcap: false                # true, or a list of run ids: their MCAPs under DIR/mcap/

Every run's config is built and validated through the config schema before the first starts
(the same one-line errors). A run's id is a hash of its effective config, so two sweeps that
share a run share its result. Runs go to an engine (rtctl.app.sweep_engines: worker
processes on this machine, or Ray tasks); each result is recorded as it finishes
(rtctl.app.results: a journal line at once, the table replaced atomically within a bounded
share of the time), so a killed sweep loses only the runs in flight, and `--resume` skips the
ids already recorded. A worker that dies is retried once, then
its run is recorded as failed with the reason.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rtctl.app import preflight
from rtctl.app.results import ResultsTable
from rtctl.app.sweep_engines import Engine, PlannedRun
from rtctl.config import RunConfig
from rtctl.config.loading import config_digest, load_config_values, read_yaml
from rtctl.errors import ConfigError
from rtctl.offline.compare import mean_interval

SPEC_KEYS = ("base", "set", "grid", "zip", "seeds", "keep_mcap")


def run_id(config: RunConfig) -> str:
    """A hash of the effective config, where the output goes left out."""
    return config_digest(config)[:16]


def planned_run(
    layers: list[Path], values: dict[str, Any], swept: dict[str, Any], keep_mcap: bool = False
) -> PlannedRun:
    """One run: the layers with `values` on top, through the schema and the pre-flight
    checks (their one-line errors), named by its config's hash."""
    config = preflight.check(load_config_values(layers, values))
    return PlannedRun(run_id(config), config, swept, keep_mcap)


def _spec_error(key: str, expected: str, found: object) -> ConfigError:
    return ConfigError(f"sweep.{key}", expected, found)


def read_spec(path: Path) -> dict[str, Any]:
    raw = read_yaml(path, "sweep")
    if not isinstance(raw, dict):
        raise _spec_error("(top level)", "a mapping of " + ", ".join(SPEC_KEYS), raw)
    unknown = [k for k in raw if k not in SPEC_KEYS]
    if unknown:
        raise _spec_error(str(unknown[0]), "one of " + ", ".join(SPEC_KEYS), unknown[0])
    return raw


def _combinations(spec: dict[str, Any]) -> Iterator[dict[str, Any]]:
    grid = spec.get("grid") or {}
    if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
        raise _spec_error("grid", "dotted keys to non-empty lists", grid)
    groups = spec.get("zip") or []
    if not isinstance(groups, list):
        raise _spec_error("zip", "a list of groups (dotted keys to equal-length lists)", groups)
    zipped: list[list[dict[str, Any]]] = []
    for i, group in enumerate(groups):
        if not isinstance(group, dict) or not group:
            raise _spec_error(f"zip[{i}]", "dotted keys to equal-length lists", group)
        lengths = {len(v) if isinstance(v, list) else -1 for v in group.values()}
        if len(lengths) != 1 or -1 in lengths or 0 in lengths:
            raise _spec_error(f"zip[{i}]", "lists of one length", group)
        n = lengths.pop()
        zipped.append([{k: v[j] for k, v in group.items()} for j in range(n)])
    names = list(grid)
    for values in itertools.product(*(grid[k] for k in names)):
        point = dict(zip(names, values, strict=True))
        for parts in itertools.product(*zipped) if zipped else [()]:
            combined = dict(point)
            for part in parts:
                combined.update(part)
            yield combined


def _seeds(spec: dict[str, Any]) -> list[int]:
    seeds = spec.get("seeds", 1)
    if isinstance(seeds, bool):
        raise _spec_error("seeds", "a count N (seeds 1..N) or a list of seeds", seeds)
    if isinstance(seeds, int):
        if seeds < 1:
            raise _spec_error("seeds", "a count >= 1 or a list of seeds", seeds)
        return list(range(1, seeds + 1))
    if isinstance(seeds, list) and seeds and all(isinstance(s, int) for s in seeds):
        return list(seeds)
    raise _spec_error("seeds", "a count N (seeds 1..N) or a list of seeds", seeds)


def plan(spec_path: Path) -> list[PlannedRun]:
    """Every run of the spec file, validated, in order; a ConfigError before anything runs."""
    return plan_spec(read_spec(spec_path), spec_path.parent)


def _files(folder: Path, value: object, key: str) -> list[Path]:
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, list) or not all(isinstance(b, str) for b in names):
        raise _spec_error(key, "a config file or a list of them", value)
    return [(folder / str(b)).resolve() for b in names]


def plan_spec(spec: dict[str, Any], folder: Path) -> list[PlannedRun]:
    """The runs of a spec already read; files are relative to `folder`. `grid` may vary
    `base` itself (a list of files, each layered after the spec's own base): a scheme a
    file describes is one grid point."""
    paths = _files(folder, spec.get("base") or [], "base")
    fixed = spec.get("set") or {}
    if not isinstance(fixed, dict):
        raise _spec_error("set", "dotted keys to values", fixed)
    keep = spec.get("keep_mcap", False)
    if not isinstance(keep, (bool, list)):
        raise _spec_error("keep_mcap", "true, false or a list of run ids", keep)
    runs = []
    seen = set()
    for point in _combinations(spec):
        values = dict(point)
        layers = list(paths)
        if "base" in values:
            layers += _files(folder, values.pop("base"), "grid.base")
        for seed in _seeds(spec):
            merged = {**fixed, **values, "reference.seed": seed, "log.out": None}
            run = planned_run(layers, merged, {**point, "reference.seed": seed})
            if run.run_id in seen:
                continue  # the same effective config twice (a key the run ignores)
            seen.add(run.run_id)
            wanted = keep is True or (isinstance(keep, list) and run.run_id in keep)
            runs.append(dataclasses.replace(run, keep_mcap=wanted))
    if not runs:
        raise _spec_error("grid", "at least one run", "none")
    return runs


# -- running --------------------------------------------------------------------------------
@dataclass
class SweepOutcome:
    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    failed: int
    wall_s: float


def sweep(
    runs: list[PlannedRun],
    out: Path,
    engine: Engine,
    resume: bool,
    progress: Callable[[str], None] | None = None,
    on_row: Callable[[dict[str, Any], int, int], None] | None = None,
) -> SweepOutcome:
    out.mkdir(parents=True, exist_ok=True)
    (out / "mcap").mkdir(exist_ok=True)
    results = ResultsTable(out / "results.parquet", resume)
    have = results.drop_failed()  # failed ones run again
    todo = [r for r in runs if r.run_id not in have]
    failed = 0
    t0 = time.perf_counter()
    total = len(todo)
    finished = 0

    def report(run: PlannedRun, row: dict[str, Any] | None, reason: str | None) -> None:
        nonlocal finished, failed
        if row is None:
            failed += 1
            row = _failure(run, reason or "unknown")
        for k, v in row.items():
            if isinstance(v, float) and not math.isfinite(v):
                row[k] = None  # nan (no truth on a rig) as a null the readers know
        row.update({k: _cell(v) for k, v in run.swept.items()})
        results.add(row)
        finished += 1
        if on_row is not None:
            on_row(row, finished, total)
        if progress is not None:
            progress(_progress_line(finished, failed, total, time.perf_counter() - t0))

    try:
        engine.execute(todo, str(out / "mcap"), report)
    finally:
        results.close()  # an interrupted sweep still leaves every finished row in the table
    return SweepOutcome(results.rows, total, len(runs) - total, failed, time.perf_counter() - t0)


def _cell(value: Any) -> Any:
    """A swept value as a table cell: a mapping or list (controller.params, a list of base
    files) as its JSON text, so every column has one type any reader knows."""
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True)
    return value


def _progress_line(finished: int, failed: int, total: int, elapsed: float) -> str:
    width = 24
    filled = round(width * finished / total) if total else width
    bar = "#" * filled + "." * (width - filled)
    eta = elapsed / finished * (total - finished) if finished else math.nan
    return (
        f"sweep [{bar}] {finished}/{total} done, {failed} failed, "
        f"{elapsed:.0f} s elapsed, ETA {eta:.0f} s"
    )


def _failure(run: PlannedRun, reason: str) -> dict[str, Any]:
    return {
        "run_id": run.run_id,
        "status": "failed",
        "error": reason,
        "stop_reason": None,
        "wall_s": None,
        "finished_at": time.time(),
        "mcap": None,
    }


def summary(rows: list[dict[str, Any]], swept: list[str]) -> str:
    """Mean, sd and 95 % interval over seeds of each point of the sweep."""
    keys = [k for k in swept if k != "reference.seed"]
    metric = "true_mse" if any(r.get("true_mse") is not None for r in rows) else "mse"
    groups: dict[tuple[Any, ...], list[float]] = {}
    for r in rows:
        if r.get("status") != "ok" or r.get(metric) is None:
            continue
        groups.setdefault(tuple(r.get(k) for k in keys), []).append(float(r[metric]))
    head = "".join(f"{k:>22}" for k in keys) + f"{'runs':>6}{metric + ' mean':>16}{'sd':>11}  95 %"
    lines = [head]
    for point, values in sorted(groups.items(), key=lambda kv: str(kv[0])):
        m = mean_interval(values)
        sd = statistics.stdev(values) if len(values) > 1 else math.nan
        cells = "".join(f"{v!s:>22}" for v in point)
        lines.append(
            f"{cells}{len(values):>6}{m.mean:>16.4g}{sd:>11.3g}  [{m.low:.4g}, {m.high:.4g}]"
        )
    return "\n".join(lines)


def main_progress(line: str) -> None:
    end = "\r" if sys.stderr.isatty() else "\n"
    print(line, end=end, file=sys.stderr, flush=True)
