"""The paper's filtered-noise reference against theory, and the simple references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import integrate, linalg, signal

from rtctl.config import ReferenceConfig
from rtctl.core.references import (
    NOISE_POLE,
    FilteredNoise,
    cascade_model,
    exact_discretisation,
    make_reference,
    noise_filter,
    stationary_covariance,
)

# ∫₀^∞ ω⁴/(ω²+a²)⁴ dω = π/(32·a³), so with H = (1/40)·s²/(s+a)⁴ and unit two-sided density
# σ² = (1/π)·(1/1600)·π/(32·a³) = 1/(51200·a³).
THEORY_VAR = 1.0 / (51200.0 * NOISE_POLE**3)


def h_squared(w: np.ndarray | float) -> np.ndarray | float:
    return (w**4 / 1600.0) / (w**2 + NOISE_POLE**2) ** 4


def test_theoretical_variance_closed_form_matches_quadrature() -> None:
    quad, _ = integrate.quad(h_squared, 0.0, np.inf, limit=200)
    assert quad / math.pi == pytest.approx(THEORY_VAR, rel=1e-8)
    assert math.sqrt(THEORY_VAR) == pytest.approx(0.0494, abs=1e-4)  # std(v_d) ≈ 0.0494


def test_filter_peak_gain() -> None:
    num, den = noise_filter()
    w, h = signal.freqs(num, den, worN=np.logspace(-3, 1, 4001))
    assert w[np.argmax(abs(h))] == pytest.approx(0.2, rel=0.01)
    assert abs(h).max() == pytest.approx(0.156, abs=1e-3)


def _samples(seed: int, dt: float, seconds: float) -> np.ndarray:
    ref = FilteredNoise(seed, dt)
    return np.array([ref.next() for _ in range(round(seconds / dt))])


def test_stationary_covariance_gives_the_theoretical_variance() -> None:
    _, _, c = cascade_model()
    assert float((c @ stationary_covariance() @ c.T)[0, 0]) == pytest.approx(THEORY_VAR, 1e-12)
    a, b, _ = cascade_model()
    p = stationary_covariance()
    assert np.allclose(a @ p + p @ a.T + b @ b.T, 0.0, atol=1e-12)  # continuous Lyapunov


def test_cascade_realises_the_paper_filter() -> None:
    a, b, c = cascade_model()
    num, den = signal.ss2tf(a, b, c, np.zeros((1, 1)))
    ref_num, ref_den = noise_filter()
    assert np.allclose(den, ref_den)
    assert np.allclose(num[0], np.concatenate(([0.0, 0.0], ref_num)), atol=1e-12)


@pytest.mark.parametrize("dt", [0.25, 1.0])
def test_closed_form_discretisation_matches_van_loan(dt: float) -> None:
    a, b, _ = cascade_model()
    n = a.shape[0]
    m = np.block([[-a, b @ b.T], [np.zeros((n, n)), a.T]]) * dt
    f = linalg.expm(m)
    ad_ref = f[n:, n:].T
    ad, qd = exact_discretisation(dt)
    assert np.allclose(ad, ad_ref, rtol=1e-12, atol=1e-14)
    assert np.allclose(qd, ad_ref @ f[:n, n:], rtol=1e-9, atol=1e-14)


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_discrete_model_keeps_the_stationary_covariance(dt: float) -> None:
    """Ad·P∞·Adᵀ + Qd = P∞: the discrete process has exactly the continuous variance at any
    step. (A unit-variance draw per sample instead of the exact increment breaks this by a
    factor of h.)"""
    ad, qd = exact_discretisation(dt)
    p = stationary_covariance()
    assert np.allclose(ad @ p @ ad.T + qd, p, rtol=1e-9, atol=1e-15)


def test_sample_variance_matches_theory() -> None:
    x = np.concatenate([_samples(seed, 0.01, 5000.0) for seed in range(8)])
    # The correlation time is tens of seconds: 40000 s give a standard error near 4 %.
    assert x.var() == pytest.approx(THEORY_VAR, rel=0.12)
    assert abs(x.mean()) < 0.005


def test_spectrum_follows_the_filter() -> None:
    dt = 0.05
    x = _samples(3, dt, 40000.0)
    f, pxx = signal.welch(x, fs=1 / dt, nperseg=8192, return_onesided=True)
    w = 2 * np.pi * f
    # one-sided PSD in per-Hz units of a process with two-sided density |H|² (per rad/s)
    expected = 2.0 * h_squared(w)
    band = (w > 0.05) & (w < 1.0)
    ratio = pxx[band] / expected[band]
    assert np.median(ratio) == pytest.approx(1.0, rel=0.15)
    assert ratio.min() > 0.5 and ratio.max() < 2.0


def test_stationary_start() -> None:
    """Across seeds, the value at t = 0 has the stationary variance (no cold start at 0)."""
    starts = np.array([FilteredNoise(seed, 0.01).initial() for seed in range(400)])
    assert starts.var() == pytest.approx(THEORY_VAR, rel=0.2)


def test_same_seed_same_noise_and_seeds_differ() -> None:
    a = _samples(7, 1e-3, 5.0)
    b = _samples(7, 1e-3, 5.0)
    c = _samples(8, 1e-3, 5.0)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_initial_is_the_first_sample() -> None:
    ref = FilteredNoise(1, 1e-3)
    first = ref.initial()
    assert ref.next() == first
    assert ref.next() != first


def test_simple_references() -> None:
    dt = 0.01
    const = make_reference(ReferenceConfig(kind="constant", value=0.7), dt)
    assert [const.next() for _ in range(3)] == [0.7, 0.7, 0.7]
    sine = make_reference(
        ReferenceConfig(kind="sine", value=0.1, amplitude=0.5, frequency_hz=2.0), dt
    )
    values = [sine.next() for _ in range(51)]
    assert values[0] == pytest.approx(0.1)
    assert values[25] == pytest.approx(0.1 + 0.5 * math.sin(2 * math.pi * 2.0 * 0.25))
    steps = make_reference(
        ReferenceConfig(kind="steps", value=0.0, amplitude=0.2, period_s=0.05), dt
    )
    levels = [steps.next() for _ in range(12)]
    assert levels == [0.2] * 5 + [-0.2] * 5 + [0.2] * 2


@given(
    pole=st.floats(-0.9999, 0.9999),
    state=st.floats(-1e3, 1e3),
    drive=st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=300),  # a block is never empty
)
def test_the_first_order_section_is_scipys_lfilter_bit_for_bit(
    pole: float, state: float, drive: list[float]
) -> None:
    from rtctl.core.references import first_order_section

    ours, ours_next = first_order_section(pole, drive, state)
    theirs, theirs_next = signal.lfilter(
        [0.0, 1.0], [1.0, -pole], np.array(drive, dtype=float), zi=[state]
    )
    assert [v.hex() for v in ours] == [float(v).hex() for v in theirs]
    assert ours_next.hex() == float(theirs_next[0]).hex()


def test_a_run_of_the_default_scenario_imports_no_scipy() -> None:
    """scipy.signal takes 0.7 s to import and scipy.linalg 0.25 s: a run's start (every sweep
    worker's) must not pay for them where the run does not use them. The filtered-noise
    reference runs its own section; the model estimator imports expm when it is built."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from rtctl.app.run import execute\n"
        "from rtctl.config import load_config\n"
        "execute(load_config(None, ['duration_s=0.05']), None, record=False)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.splitlines()[-1] == "[]"
