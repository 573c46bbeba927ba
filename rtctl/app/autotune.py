"""`rtctl autotune`: the search for the settings that win on the identified rig.

Each trial is a set of runs (one a tuning seed, each on its friction draw where `--robust`)
through the sweep engines, its rows in the same results table as `rtctl sweep`'s
(`DIR/results.parquet`). Optuna's TPE sampler proposes the trials: it handles the categorical
observer kind and the gain that exists only beside an observer, which CMA-ES does not; a
batch of trials (one per worker) is asked at once, the constant liar keeping them apart.

The study is kept on disk as a journal of finished batches (`DIR/trials.jsonl`), and the
sampler is rebuilt from it before every batch, seeded by the batch's index: a run killed at
any moment and `--resume`d asks exactly the trials the uninterrupted one would, and the runs
the lost batch had finished are found in the results table (a run's id is its config's
hash) rather than run again.

The score of a trial is the mean true-velocity mse over its runs; under `--robust`, the mean
plus one standard deviation over the friction draws — a gain that wins on the nominal plant
and loses badly on a plausible one pays for it, and with a few draws a trial can afford, a
worst quantile would be the noisiest of estimates. It is searched on a log scale. A trial
with a run that tripped a safety stop, failed, diverged or held the command at its limit
for more than `max_saturation` of the time is infeasible (an Optuna constraint), whatever
its mse.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import optuna

from rtctl.app.autotune_space import Dimension, Space, config_values
from rtctl.app.sweep import planned_run, sweep
from rtctl.app.sweep_engines import Engine, PlannedRun
from rtctl.errors import ConfigError, ConfigFileError

JOURNAL = "trials.jsonl"
RISK_SD = 1.0  # the robust score: mean + this many standard deviations over the draws
INFEASIBLE_LOG_MSE = 3.0  # the value told for an infeasible trial (log10 mse; far above any)


@dataclass(frozen=True)
class TuneRequest:
    layers: list[Path]
    base: dict[str, Any]  # the tuning plant's keys and the user's --set values
    space: Space
    trials: int
    seeds: list[int]
    draws: list[dict[str, float]]  # one a seed (empty: the nominal plant)
    batch: int
    sampler_seed: int
    max_saturation: float
    robust: bool


@dataclass
class TrialRecord:
    number: int
    batch: int
    params: dict[str, Any]
    value: float  # log10 of the score (INFEASIBLE_LOG_MSE where infeasible)
    feasible: bool
    reason: str  # why infeasible; "" where feasible
    mse: list[float] = field(default_factory=list)  # true-velocity mse, a run each
    near_zero_mse: list[float] = field(default_factory=list)

    @property
    def score(self) -> float:
        return float(10.0**self.value)


def distribution(dim: Dimension) -> optuna.distributions.BaseDistribution:
    if dim.choices:
        return optuna.distributions.CategoricalDistribution(dim.choices)
    if dim.integer:
        return optuna.distributions.IntDistribution(int(dim.low), int(dim.high), log=dim.log)
    return optuna.distributions.FloatDistribution(dim.low, dim.high, log=dim.log)


def _suggest_one(trial: optuna.Trial, dim: Dimension) -> Any:
    if dim.choices:
        return trial.suggest_categorical(dim.key, list(dim.choices))
    if dim.integer:
        return trial.suggest_int(dim.key, int(dim.low), int(dim.high), log=dim.log)
    return trial.suggest_float(dim.key, dim.low, dim.high, log=dim.log)


def suggest(trial: optuna.Trial, space: Space) -> dict[str, Any]:
    """The trial's point, define-by-run: the observer's gain only where there is one."""
    params: dict[str, Any] = {}
    kind = space.get("observer.kind")
    if kind is not None:
        params[kind.key] = _suggest_one(trial, kind)
    for dim in space.dimensions:
        if dim is kind or (dim.key == "observer.gain" and params.get("observer.kind") == "none"):
            continue
        params[dim.key] = _suggest_one(trial, dim)
    return params


def read_journal(path: Path) -> list[TrialRecord]:
    """The trials of every batch written whole (a torn last batch is asked again)."""
    if not path.exists():
        return []
    lines = []
    for text in path.read_text(encoding="utf-8").splitlines():
        try:
            lines.append(json.loads(text))
        except json.JSONDecodeError:
            break  # the write a kill interrupted: it and what follows are not kept
    records: list[TrialRecord] = []
    for entry in lines:
        if entry.get("end_of_batch") is not None:
            continue
        records.append(TrialRecord(**entry))
    ends = {e["end_of_batch"] for e in lines if e.get("end_of_batch") is not None}
    return [r for r in records if r.batch in ends]


def _append_batch(path: Path, batch: int, records: list[TrialRecord]) -> None:
    with path.open("a", encoding="utf-8") as f:
        for r in records:
            f.write(json.dumps(asdict(r)) + "\n")
        f.write(json.dumps({"end_of_batch": batch}) + "\n")
        f.flush()
        os.fsync(f.fileno())


def rebuild_study(request: TuneRequest, history: list[TrialRecord], batch: int) -> optuna.Study:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(
            seed=request.sampler_seed * 100_003 + batch,
            constant_liar=True,
            multivariate=True,
            group=True,
            n_startup_trials=min(10, max(1, request.trials // 10)),
        )
        study = optuna.create_study(direction="minimize", sampler=sampler)
        for r in history:
            dists = {k: distribution(_dim(request.space, k)) for k in r.params}
            study.add_trial(
                optuna.trial.create_trial(
                    params=r.params,
                    distributions=dists,
                    value=r.value,
                    constraints={"infeasible": 0.0 if r.feasible else 1.0},
                )
            )
    return study


def _dim(space: Space, key: str) -> Dimension:
    dim = space.get(key)
    if dim is None:
        raise ConfigFileError(f"autotune: the journal has {key}, which the space does not")
    return dim


def trial_runs(request: TuneRequest, number: int, params: dict[str, Any]) -> list[PlannedRun]:
    """The trial's runs, each config through the schema and the pre-flight checks."""
    runs = []
    for i, seed in enumerate(request.seeds):
        values = {**request.base, **config_values(params), **request.draws[i]}
        values["reference.seed"] = seed
        swept = {"trial": number, **params, "reference.seed": seed, "draw": i}
        runs.append(planned_run(request.layers, values, swept))
    return runs


def score(request: TuneRequest, rows: list[dict[str, Any] | None]) -> tuple[float, bool, str]:
    """(log10 score, feasible, why not) from the trial's rows, a run each."""
    mse = []
    for row in rows:
        if row is None or row.get("status") != "ok":
            return INFEASIBLE_LOG_MSE, False, (row or {}).get("error") or "a run failed"
        if row.get("stop_reason") != "completed":
            return INFEASIBLE_LOG_MSE, False, f"a safe stop: {row.get('stop_reason')}"
        enabled = row.get("enabled_cycles") or 0
        share = (row.get("saturated_cycles") or 0) / enabled if enabled else 1.0
        if share > request.max_saturation:
            return INFEASIBLE_LOG_MSE, False, f"at the output limit {100 * share:.1f} % of cycles"
        value = row.get("true_mse")
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            return INFEASIBLE_LOG_MSE, False, f"diverged (true mse {value})"
        mse.append(float(value))
    risk = statistics.fmean(mse)
    if request.robust and len(mse) > 1:
        risk += RISK_SD * statistics.stdev(mse)
    return math.log10(risk), True, ""


def autotune(
    request: TuneRequest,
    out: Path,
    engine: Engine,
    resume: bool,
    say: Callable[[str], None] = print,
) -> list[TrialRecord]:
    """Every trial of the study, the ones a `--resume` found included."""
    out.mkdir(parents=True, exist_ok=True)
    journal = out / JOURNAL
    if journal.exists() and not resume:
        raise ConfigFileError(f"autotune: {journal} exists; pass --resume to continue it")
    records = read_journal(journal) if resume else []
    if resume and records:
        say(f"resumed: {len(records)} trials found in {journal}")
    batch = 1 + max((r.batch for r in records), default=-1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        while len(records) < request.trials:
            records += _one_batch(request, out, engine, records, batch)
            best, last = best_trial(records), records[-1]
            said = f"score {last.score:.4g}" if last.feasible else f"infeasible: {last.reason}"
            lead = f"trial {len(records)}/{request.trials}: {said}"
            say(f"{lead}; best #{best.number} {best.score:.4g}" if best else lead)
            batch += 1
    return records


def _one_batch(
    request: TuneRequest, out: Path, engine: Engine, history: list[TrialRecord], batch: int
) -> list[TrialRecord]:
    study = rebuild_study(request, history, batch)
    planned: list[tuple[int, dict[str, Any], list[PlannedRun] | str]] = []
    for _ in range(min(request.batch, request.trials - len(history))):
        trial = study.ask()
        params = suggest(trial, request.space)
        number = len(history) + len(planned)
        try:
            planned.append((number, params, trial_runs(request, number, params)))
        except ConfigError as exc:  # a point the pre-flight checks refuse: infeasible
            planned.append((number, params, str(exc)))
    todo: dict[str, PlannedRun] = {}
    for _, _, runs in planned:
        if not isinstance(runs, str):
            todo.update((r.run_id, r) for r in runs)
    rows = {r["run_id"]: r for r in sweep(list(todo.values()), out, engine, True).rows}
    records = []
    for number, params, runs in planned:
        if isinstance(runs, str):
            records.append(TrialRecord(number, batch, params, INFEASIBLE_LOG_MSE, False, runs))
            continue
        got = [rows.get(r.run_id) for r in runs]
        value, feasible, reason = score(request, got)
        ok = [g for g in got if g is not None]
        records.append(
            TrialRecord(
                number,
                batch,
                params,
                value,
                feasible,
                reason,
                [float(g["true_mse"]) for g in ok if g.get("true_mse") is not None],
                [float(g["near_zero_true_mse"]) for g in ok if g.get("near_zero_true_mse")],
            )
        )
    _append_batch(out / JOURNAL, batch, records)
    return records


def best_trial(records: list[TrialRecord]) -> TrialRecord | None:
    """The feasible trial of lowest score; the earliest of equals."""
    feasible = [r for r in records if r.feasible]
    return min(feasible, key=lambda r: (r.value, r.number)) if feasible else None
