"""`rtctl autotune`: bad spaces refused before any run, the scoring's feasibility rules, the
friction draws, the journal's torn batch, a killed search resumed to the same trials, and a
short search end to end whose fragment loads as a config layer."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from rtctl.app.autotune import (
    INFEASIBLE_LOG_MSE,
    JOURNAL,
    TrialRecord,
    TuneRequest,
    autotune,
    best_trial,
    read_journal,
    score,
)
from rtctl.app.autotune_plant import (
    friction_draws,
    read_identification,
    robust_mode,
    tuning_values,
)
from rtctl.app.autotune_space import (
    Dimension,
    Space,
    check_space,
    config_values,
    default_space,
)
from rtctl.app.cli import main
from rtctl.app.sweep_engines import PlannedRun, Report, run_one
from rtctl.config import load_config
from rtctl.errors import ConfigError


class SerialEngine:
    """Runs in this process, one after another: the engines' contract without the spawn."""

    name = "serial"

    def __init__(self) -> None:
        self.ran: list[str] = []

    def execute(self, runs: list[PlannedRun], mcap_dir: str, report: Report) -> None:
        for run in runs:
            self.ran.append(run.run_id)
            report(run, run_one(run, mcap_dir), None)


FRAGMENT = """\
# rtctl identify --model lugre: 2026-12-17 18:09:08
# rig config sha256 1a04d6ad4edf; 280 s of experiments
# 95 % intervals and how each value was got:
#   fc: [0.279684, 0.280261] (fitted to the staircase)
#   fs: [0.329343, 0.33056] (from the breakaway trajectories)
#   vs: [0.00881153, 0.0113976] (from the breakaway trajectories)
#   sigma2: [nan, nan] (the two directions agree exactly)
#   sigma0: from the breakaway trajectories, simulated, 95 % [955.9, 1013]: the sine moved 0
observer:
  kind: lugre
  model: {fs: 0.33, fc: 0.28, vs: 0.01, sigma0: 980.0, sigma1: 12.0, sigma2: 0.0177}
"""


@pytest.mark.parametrize(
    ("space", "said"),
    [
        ({"controller.kpp": {"low": 1, "high": 2}}, "controller.kpp"),
        ({"controller.kp": {"low": -4, "high": 2}}, "controller.kp: expected a number >= 0"),
        ({"controller.kp": {"low": 8, "high": 2}}, "low < high"),
        ({"controller.output_limit": {"low": -5.0, "high": -1.0}}, "controller.output_limit"),
        ({"observer.kind": {"choices": ["none", "lugre2"]}}, "observer.kind"),
        ({}, "autotune.space"),
    ],
)
def test_a_bad_space_is_one_line_and_exit_2_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], space: dict[str, Any], said: str
) -> None:
    spec = tmp_path / "space.yaml"
    spec.write_text(yaml.safe_dump(space))
    out = tmp_path / "out"
    code = main(["autotune", "--space", str(spec), "--trials", "2", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and said in err and "\n" not in err
    assert not out.exists()  # nothing ran, nothing written


def test_config_values_make_ki_from_the_zero_and_drop_a_gain_without_observer() -> None:
    values = config_values(
        {
            "controller.kp": 8.0,
            "pi_zero": 4.0,
            "observer.kind": "none",
            "observer.gain": 0.3,
        }
    )
    assert values == {"controller.kp": 8.0, "controller.ki": 32.0, "observer.kind": "none"}


def test_a_winner_at_a_bound_is_said_to_sit_at_the_edge() -> None:
    dim = Dimension("controller.kp", 1.0, 1024.0, log=True)
    assert dim.at_edge(1.2) == "low" and dim.at_edge(900.0) == "high"
    assert dim.at_edge(32.0) is None  # the middle of the log range


def test_the_default_space_follows_the_config() -> None:
    fine = default_space(load_config(None, ["observer.kind=none"]))
    assert "observer.gain" not in fine.names()
    assert "encoder.estimator.bandwidth_hz" not in fine.names()  # the drive's velocity
    coarse = default_space(
        load_config(None, ["encoder.counts_per_rev=4096", "encoder.velocity_source=model"])
    )
    kind = coarse.get("observer.kind")
    assert kind is not None and kind.choices == ("none", "lugre")
    bandwidth = coarse.get("encoder.estimator.bandwidth_hz")
    assert bandwidth is not None and bandwidth.low < bandwidth.high
    check_space(coarse, [], {})  # its bounds pass the schema


def _request(**kw: Any) -> TuneRequest:
    config = load_config(None, [])
    base = tuning_values(config, 2.0)
    fields: dict[str, Any] = {
        "layers": [],
        "base": base,
        "space": Space(
            (
                Dimension("controller.kp", 2.0, 64.0, log=True),
                Dimension("pi_zero", 1.0, 16.0, log=True),
            )
        ),
        "trials": 6,
        "seeds": [501],
        "draws": [{}],
        "batch": 2,
        "sampler_seed": 3,
        "max_saturation": 0.01,
        "robust": False,
    }
    fields.update(kw)
    return TuneRequest(**fields)


def _row(**kw: Any) -> dict[str, Any]:
    row = {
        "status": "ok",
        "stop_reason": "completed",
        "enabled_cycles": 1000,
        "saturated_cycles": 0,
        "true_mse": 1e-6,
    }
    row.update(kw)
    return row


def test_a_trial_that_stops_saturates_or_diverges_is_infeasible() -> None:
    req = _request()
    assert score(req, [_row()]) == (pytest.approx(-6.0), True, "")
    stopped = score(req, [_row(), _row(stop_reason="velocity 60 beyond 50")])
    assert stopped[:2] == (INFEASIBLE_LOG_MSE, False) and "safe stop" in stopped[2]
    held = score(req, [_row(saturated_cycles=11)])  # 1.1 % > 1 %
    assert held[1] is False and "output limit" in held[2]
    assert score(req, [_row(saturated_cycles=10)])[1] is True
    assert score(req, [_row(true_mse=math.inf)])[1] is False
    assert score(req, [None])[1] is False


def test_the_robust_score_is_the_mean_plus_one_spread() -> None:
    rows = [_row(true_mse=1e-6), _row(true_mse=3e-6)]
    plain = score(_request(), rows)[0]
    robust = score(_request(robust=True), rows)[0]
    assert plain == pytest.approx(math.log10(2e-6))
    assert robust == pytest.approx(math.log10(2e-6 + math.sqrt(2e-12)))


def test_the_draws_come_from_identify_s_intervals_and_keep_fc_below_fs(tmp_path: Path) -> None:
    frag = tmp_path / "identified.yaml"
    frag.write_text(FRAGMENT)
    ident = read_identification([frag])
    assert set(ident.intervals) == {"fc", "fs", "vs", "sigma0"}  # a nan interval is not one
    assert ident.intervals["sigma0"] == (955.9, 1013.0)
    config = load_config([frag], [])
    draws, ranges = friction_draws(config, "intervals", ident, 50, seed=7)
    assert draws == friction_draws(config, "intervals", ident, 50, seed=7)[0]
    for d in draws:
        for name, (lo, hi) in ranges.items():
            value = d[f"sim.friction.{name}"]
            assert lo <= value <= hi or (name == "fc" and value < d["sim.friction.fs"])
        assert d["sim.friction.fc"] < d["sim.friction.fs"]
    pct, _ = friction_draws(config, robust_mode("20"), ident, 50, seed=1)
    assert all(0.8 * 0.01 <= d["sim.friction.vs"] <= 1.2 * 0.01 for d in pct)
    with pytest.raises(ConfigError, match=r"autotune\.robust"):
        friction_draws(load_config(None, []), "intervals", read_identification([]), 2, 1)
    with pytest.raises(ConfigError, match="percentage"):
        robust_mode("150")


def test_a_torn_batch_is_asked_again(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    records = autotune(_request(trials=4), out, SerialEngine(), False, say=lambda s: None)
    journal = out / JOURNAL
    whole = journal.read_text()
    lines = whole.splitlines()
    # the second batch's trials written, its end mark not: a kill mid-write
    journal.write_text("\n".join(lines[:-1]) + "\n" + '{"number": 9, "bat')
    kept = read_journal(journal)
    assert [r.number for r in kept] == [0, 1]
    assert kept == records[:2]


def test_a_killed_search_resumed_asks_the_same_trials_and_finds_the_same_winner(
    tmp_path: Path,
) -> None:
    whole = autotune(_request(), tmp_path / "a", SerialEngine(), False, say=lambda s: None)
    killed = tmp_path / "b"
    autotune(_request(trials=2), killed, SerialEngine(), False, say=lambda s: None)
    engine = SerialEngine()
    resumed = autotune(_request(), killed, engine, True, say=lambda s: None)
    assert [r.params for r in resumed] == [r.params for r in whole]
    assert [r.value for r in resumed] == [r.value for r in whole]
    assert len(engine.ran) == 4  # only the trials not yet done ran
    best = best_trial(resumed)
    assert best is not None and best == best_trial(whole)
    assert all(isinstance(r, TrialRecord) for r in resumed)


def _small_search(space: Path, out: Path, *extra: str) -> list[str]:
    """A search of four trials, a run each, two workers, judged on two seeds."""
    return [
        "autotune", "--space", str(space), "--trials", "4", "--seeds", "1", "--jobs", "2",
        "--judge-seeds", "2", "--out", str(out), *extra,
    ]  # fmt: skip


def test_a_short_search_end_to_end_writes_a_fragment_that_loads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    space = tmp_path / "space.yaml"
    space.write_text(
        yaml.safe_dump(
            {
                "controller.kp": {"low": 2, "high": 64, "log": True},
                "observer.gain": {"low": 0.05, "high": 2.0, "log": True},
            }
        )
    )
    out = tmp_path / "tune"
    args = _small_search(space, out, "--duration", "2", "--verify", "--verify-seconds", "1")
    assert main(args) == 0
    said = capsys.readouterr().out
    assert "winner: trial #" in said and "measured mse" in said
    tuned = out / "tuned.yaml"
    text = tuned.read_text()
    assert "predicted true-velocity mse" in text and "rig config sha256" in text
    layered = load_config([tuned], [])
    winner = best_trial(read_journal(out / JOURNAL))
    assert winner is not None
    assert layered.controller.kp == pytest.approx(winner.params["controller.kp"])
    assert layered.observer.gain == pytest.approx(winner.params["observer.gain"])
    for name in ("history.csv", "summary.json", "summary.txt", "history.png"):
        assert (out / "report" / name).exists()
    assert len((out / "report" / "history.csv").read_text().splitlines()) == 5


def test_a_search_on_ray_joins_once_and_keeps_its_rows(tmp_path: Path) -> None:
    """The Ray engine (a local cluster of the search's own), held for the whole search."""
    pytest.importorskip("ray")
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump({"controller.kp": {"low": 2, "high": 64, "log": True}}))
    out = tmp_path / "tune"
    args = _small_search(space, out, "--duration", "1", "--engine", "ray")
    assert main(args) == 0
    records = read_journal(out / JOURNAL)
    assert len(records) == 4 and all(r.feasible for r in records)
    assert (out / "tuned.yaml").exists()
