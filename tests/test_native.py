"""The compiled hot path (tools/build_native.py): the same results as the interpreted code,
and a build older than its source refused.

The rows marked `native` need a build in the tree and RTCTL_TEST_NATIVE=1 (CI builds one and
runs the whole suite again against it); the rest run everywhere.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from rtctl import native
from rtctl.errors import RtctlError

needs_build = pytest.mark.skipif(
    os.environ.get("RTCTL_TEST_NATIVE") != "1",
    reason="set RTCTL_TEST_NATIVE=1 after python tools/build_native.py",
)


def test_every_hot_path_module_has_a_source_to_compile() -> None:
    for module in native.HOT_PATH:
        assert native.source_path(module).is_file(), module


def test_a_module_edited_after_the_build_is_stale_and_one_left_alone_is_not() -> None:
    fresh, edited = native.HOT_PATH[0], native.HOT_PATH[1]
    built = {fresh: native.source_hash(fresh), edited: "0" * 64}
    assert native.stale_modules([fresh, edited], built) == [edited]
    assert native.stale_modules([fresh], {}) == [fresh]  # no manifest: nothing is trusted
    assert native.stale_modules([], {}) == []  # interpreted: nothing to check


def test_a_stale_build_stops_a_run_with_what_to_do(monkeypatch: pytest.MonkeyPatch) -> None:
    module = "rtctl.core.plant"
    monkeypatch.setattr(native, "compiled_modules", lambda: [module])
    monkeypatch.setattr(native, "read_manifest", lambda: {module: "0" * 64})
    native.check_fresh.cache_clear()
    try:
        with pytest.raises(RtctlError, match=r"rtctl/core/plant\.py.*build_native\.py --clean"):
            native.check_fresh()
    finally:
        native.check_fresh.cache_clear()


# A run in a fresh interpreter: its figures as exact JSON (floats as hex). Interpreted
# (RTCTL_INTERPRETED=1), the import system prefers each .py to the extension beside it.
_RUN = """
import dataclasses, json, sys
from rtctl import native
from rtctl.app.run import execute
from rtctl.config import load_config
stats = execute(load_config(None, sys.argv[1:]), None, record=False).stats
row = {  # the figures; the latency histograms are wall-clock, not results
    k: v.hex() if isinstance(v, float) else v
    for k, v in dataclasses.asdict(stats).items() if isinstance(v, (int, float, str))
}
print(json.dumps({"compiled": native.compiled_modules(), "stats": row}))
"""

SCENARIOS = {
    "paper, LuGre": ["duration_s=6"],
    "GMS, 4 096 counts, model estimator": [
        "duration_s=6",
        "observer.kind=gms",
        "encoder.counts_per_rev=4096",
        "encoder.velocity_source=model",
    ],
    # a Stribeck curve of another shape than the paper's: its power is the C library's
    "a contact of δ 0.7, observer and rig": [
        "duration_s=3",
        "sim.friction.stribeck_exponent=0.7",
        "observer.model.stribeck_exponent=0.7",
    ],
    "CiA 402, faults on its TPDOs": [
        "duration_s=3",
        "protocol=cia402",
        "sim.faults.drop_feedback=0.02",
        "sim.faults.seed=5",
    ],
    "faults on the bus": [
        "duration_s=3",
        "sim.faults.drop_feedback=0.02",
        "sim.faults.corrupt_feedback=0.01",
        "sim.faults.seed=3",
    ],
}


def _run(mode: str, sets: list[str], script: str = _RUN) -> dict[str, object]:
    env = {**os.environ, "RTCTL_INTERPRETED": "1" if mode == "interpreted" else "0"}
    done = subprocess.run(
        [sys.executable, "-c", script, *sets], capture_output=True, text=True, check=True, env=env
    )
    result: dict[str, object] = json.loads(done.stdout.splitlines()[-1])
    return result


# The breakaway fit's two simulations of a slow ramp in a fresh interpreter: the continuous
# LuGre model from its creep (breakaway_ode) and a GMS contact by the plant's fixed steps.
# The identify tests marked `heavy` run only compiled in CI (its README pass, on the build);
# these rows are what shows their numerics are the interpreted sources' too.
_RAMP = """
import json, math
import numpy as np
from rtctl import native
from rtctl.config import load_config
from rtctl.core.plant_model import plant_parameters
from rtctl.offline.identify_breakaway import BreakawaySimulator, BreakawayTrace
config = load_config(None, [])
plant = plant_parameters(config.plant)
q = 2.0 * math.pi / 4096
command = 0.27 + 0.05 * np.arange(4000) * 1e-3  # 0.9·Fc to past Fs in 4 s, at 1 kHz
levels = np.arange(1, 33) - 0.5  # up to 33 counts, just past 0.05 rad
trace = BreakawayTrace(command, levels, levels, 1e-3, rate=0.05)
def slid(gms, stiffness, exponent=2.0):
    sim = BreakawaySimulator(trace, q, 0.3, 0.02, plant, gms, 2, exponent=exponent)
    counts = sim.travelled(np.array([0.4, 0.01, math.log10(stiffness), 0.0]))
    return [float(x).hex() for x in counts * q]
print(json.dumps({
    "compiled": native.compiled_modules(),
    "lugre": slid(None, 1500.0),
    "lugre, δ 0.7": slid(None, 1500.0, 0.7),
    "gms, δ 3": slid(config.observer.model.gms, config.observer.model.gms.stiffness, 3.0),
    "gms": slid(config.observer.model.gms, config.observer.model.gms.stiffness),
}))
"""


@needs_build
def test_the_build_covers_the_whole_hot_path() -> None:
    assert native.compiled_modules() == list(native.HOT_PATH)
    native.check_fresh()  # and it is the build of these sources


@needs_build
@pytest.mark.parametrize("sets", SCENARIOS.values(), ids=SCENARIOS.keys())
def test_compiled_runs_are_bit_identical_to_interpreted_ones(sets: list[str]) -> None:
    compiled, interpreted = _run("compiled", sets), _run("interpreted", sets)
    assert compiled["compiled"] == list(native.HOT_PATH)
    assert interpreted["compiled"] == []
    assert compiled["stats"] == interpreted["stats"]


@needs_build
def test_compiled_breakaway_simulations_are_bit_identical_to_interpreted_ones() -> None:
    compiled, interpreted = _run("compiled", [], _RAMP), _run("interpreted", [], _RAMP)
    assert compiled["compiled"] == list(native.HOT_PATH) and interpreted["compiled"] == []
    for model in ("lugre", "gms", "lugre, δ 0.7", "gms, δ 3"):
        samples = compiled[model]
        assert isinstance(samples, list) and float.fromhex(samples[-1]) > 0.05  # it slid
        assert samples == interpreted[model], model
