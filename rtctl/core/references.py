"""Reference velocities, one sample per control cycle.

They live in rtctl, not sim/, because the rig needs them as much as the simulation: the paper's
filtered-noise scenario is run on the real test-bed too.

`filtered-noise` is the paper's v_d = H(s)·w with H(s) = (1/40)·s²/(s + a)⁴, a = 0.2, and w
white noise of two-sided spectral density 1, discretised exactly: H is realised as four
cascaded lags x₁' = −a·x₁ + w, x_{i+1}' = −a·x_{i+1} + x_i, with v_d = (x₂ − 2a·x₃ + a²·x₄)/40
(that is s²·x₄/40). Over a step h the state moves by the matrix exponential, a Jordan block
whose entries are p·h^j/j! with p = e^(−a·h), plus a Gaussian increment whose covariance is
the exact integral, both in closed form. The run starts from a draw of the stationary state, so
t = 0 is not special.

Why not `cont2discrete` and `lfilter` on the transfer function: a quadruple pole at
z = e^(−a·h) ≈ 0.9998 makes the expanded polynomial so ill-conditioned at h = 1 ms that the
output variance comes out 14 % low. Here every recursion is a first-order section with the
exact pole (`first_order_section`, lfilter's arithmetic) without loss.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from rtctl.config import ReferenceConfig

NOISE_GAIN = 1.0 / 40.0
NOISE_POLE = 0.2
BLOCK = 4096
ORDER = 4


class Reference(Protocol):
    def next(self) -> float:
        """The reference for the next cycle (the first call gives t = 0)."""

    def initial(self) -> float:
        """The value at t = 0, without consuming it."""

    def apply(self, cfg: ReferenceConfig, velocity: float) -> None:
        """Its section's live change (the offset and amplitude of those that have them), from
        the next value on; the schema refuses a change for a kind that uses none."""


def noise_filter() -> tuple[np.ndarray, np.ndarray]:
    """H(s) as (numerator, denominator) in descending powers of s."""
    den = np.poly([-NOISE_POLE] * ORDER)
    return np.array([NOISE_GAIN, 0.0, 0.0]), den


def cascade_model() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the cascade realisation of H: ẋ = A·x + B·w, v_d = C·x."""
    a = NOISE_POLE
    big_a = -a * np.eye(ORDER) + np.eye(ORDER, k=-1)
    big_b = np.zeros((ORDER, 1))
    big_b[0, 0] = 1.0
    big_c = NOISE_GAIN * np.array([[0.0, 1.0, -2.0 * a, a * a]])
    return big_a, big_b, big_c


def _chain_gram(n_i: int, n_j: int, upper: float) -> float:
    """∫₀^upper e^(−2a·σ)·σ^(i+j)/(i!·j!) dσ for the Jordan chain, by Gauss–Legendre on the
    scaled variable σ = upper·u (exact to rounding for this smooth integrand)."""
    nodes, weights = np.polynomial.legendre.leggauss(24)
    u = 0.5 * (nodes + 1.0)
    n = n_i + n_j
    integrand = np.exp(-2.0 * NOISE_POLE * upper * u) * u**n
    integral = 0.5 * float(weights @ integrand) * upper ** (n + 1)
    return integral / (math.factorial(n_i) * math.factorial(n_j))


def exact_discretisation(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Qd): x_{k+1} = Ad·x_k + η_k with η_k ~ N(0, Qd), in closed form.

    e^(A·σ) is the Jordan block with entries e^(−a·σ)·σ^(i−j)/(i−j)!, and the noise enters x₁,
    so Qd[i, j] = ∫₀^h e^(−2a·σ)·σ^(i+j)/(i!·j!) dσ. (expm of Van Loan's matrix loses the
    smallest of these entries, which are near h⁷ ≈ 1e-21 at 1 ms.)
    """
    p = math.exp(-NOISE_POLE * dt)
    ad = np.zeros((ORDER, ORDER))
    qd = np.zeros((ORDER, ORDER))
    for i in range(ORDER):
        for j in range(ORDER):
            if j <= i:
                ad[i, j] = p * dt ** (i - j) / math.factorial(i - j)
            qd[i, j] = _chain_gram(i, j, dt)
    return ad, qd


def stationary_covariance() -> np.ndarray:
    """P∞[i, j] = ∫₀^∞ e^(−2a·σ)·σ^(i+j)/(i!·j!) dσ = (i+j)!/(i!·j!·(2a)^(i+j+1))."""
    two_a = 2.0 * NOISE_POLE
    return np.array(
        [
            [
                math.factorial(i + j)
                / (math.factorial(i) * math.factorial(j) * two_a ** (i + j + 1))
                for j in range(ORDER)
            ]
            for i in range(ORDER)
        ]
    )


def _scaled_cholesky(cov: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Cholesky factor of cov, taken on diag(1/scale)·cov·diag(1/scale): entries of Qd span
    twenty orders of magnitude at small h, too many for a plain Cholesky."""
    inner = cov / np.outer(scale, scale)
    factor: np.ndarray = np.linalg.cholesky(inner) * scale[:, None]
    return factor


def first_order_section(pole: float, drive: list[float], state: float) -> tuple[list[float], float]:
    """x_{k+1} = pole·x_k + u_k over `drive` from x_0 = `state`: the outputs and the next
    state. It is scipy's `lfilter([0, 1], [1, -pole], drive, zi=[state])` in lfilter's own
    arithmetic (transposed direct form II: y = z + b0·u, z = b1·u − a1·y), so the outputs are
    bit for bit scipy's (tests/test_references.py) without importing scipy.signal, which
    takes 0.7 s of every process's start (a sweep worker's, a short run's)."""
    b0, b1, a1 = 0.0, 1.0, -pole
    z = state
    out = [0.0] * len(drive)
    for k, u in enumerate(drive):
        y = z + b0 * u
        z = b1 * u - a1 * y
        out[k] = y
    return out, z


class FilteredNoise:
    def __init__(self, seed: int, dt: float) -> None:
        ad, qd = exact_discretisation(dt)
        self._pole = math.exp(-NOISE_POLE * dt)
        # Ad is lower triangular: row i feeds x_i from x_0..x_{i-1} (off-diagonal) and itself.
        self._feed = ad
        self._noise_factor = _scaled_cholesky(qd, dt ** (np.arange(ORDER) + 0.5))
        self._c = cascade_model()[2][0]
        self._rng = np.random.default_rng(seed)
        p_inf = stationary_covariance()
        x0 = _scaled_cholesky(p_inf, np.sqrt(np.diag(p_inf))) @ self._rng.standard_normal(ORDER)
        # The state of each first-order section x_{k+1} = p·x_k + u_k: its next output.
        self._state = [float(x) for x in x0]
        self._buffer = self._block()
        self._index = 0

    def _block(self) -> list[float]:
        eta = self._noise_factor @ self._rng.standard_normal((ORDER, BLOCK))
        states: list[np.ndarray] = []
        for i in range(ORDER):
            drive = eta[i].copy()
            for j in range(i):
                # x_{i,k+1} also gets Ad[i, j]·x_{j,k}: the earlier states at step k.
                drive += self._feed[i, j] * states[j]
            x, self._state[i] = first_order_section(self._pole, drive.tolist(), self._state[i])
            states.append(np.array(x))
        y = self._c @ np.vstack(states)
        values: list[float] = y.tolist()
        return values

    def initial(self) -> float:
        return self._buffer[self._index]

    def next(self) -> float:
        if self._index == BLOCK:
            self._buffer = self._block()
            self._index = 0
        value = self._buffer[self._index]
        self._index += 1
        return value

    def apply(self, cfg: ReferenceConfig, velocity: float) -> None:
        """The paper's noise is fixed at start (nothing of it is tunable online)."""


class Constant:
    def __init__(self, value: float) -> None:
        self.value = value

    def initial(self) -> float:
        return self.value

    def next(self) -> float:
        return self.value

    def apply(self, cfg: ReferenceConfig, velocity: float) -> None:
        self.value = cfg.value  # a constant has no amplitude


class Sine:
    def __init__(self, offset: float, amplitude: float, frequency_hz: float, dt: float) -> None:
        self.offset, self.amplitude = offset, amplitude
        self.step = 2.0 * math.pi * frequency_hz * dt
        self.k = 0

    def apply(self, cfg: ReferenceConfig, velocity: float) -> None:
        self.offset, self.amplitude = cfg.value, cfg.amplitude

    def initial(self) -> float:
        return self.offset + self.amplitude * math.sin(self.step * self.k)

    def next(self) -> float:
        value = self.initial()
        self.k += 1
        return value


class Steps:
    """A square wave: value ± amplitude, switching every period_s."""

    def __init__(self, offset: float, amplitude: float, period_s: float, dt: float) -> None:
        self.offset, self.amplitude = offset, amplitude
        self.cycles_per_level = max(1, round(period_s / dt))
        self.k = 0

    def apply(self, cfg: ReferenceConfig, velocity: float) -> None:
        self.offset, self.amplitude = cfg.value, cfg.amplitude

    def initial(self) -> float:
        level = 1.0 if (self.k // self.cycles_per_level) % 2 == 0 else -1.0
        return self.offset + self.amplitude * level

    def next(self) -> float:
        value = self.initial()
        self.k += 1
        return value


class Levels:
    """Each level held for its dwell, in order; the last one held after."""

    def __init__(self, levels: tuple[float, ...], dwell_s: tuple[float, ...], dt: float) -> None:
        self.levels = levels
        self.ends = [round(sum(dwell_s[: i + 1]) / dt) for i in range(len(dwell_s))]
        self.k = 0
        self.i = 0

    def initial(self) -> float:
        return self.levels[self.i]

    def apply(self, cfg: ReferenceConfig, velocity: float) -> None:
        """The staircase is fixed at start (nothing of it is tunable online)."""

    def next(self) -> float:
        while self.i < len(self.ends) - 1 and self.k >= self.ends[self.i]:
            self.i += 1
        self.k += 1
        return self.levels[self.i]


def make_reference(cfg: ReferenceConfig, dt: float) -> Reference:
    if cfg.kind == "filtered-noise":
        return FilteredNoise(cfg.seed, dt)
    if cfg.kind == "constant":
        return Constant(cfg.value)
    if cfg.kind == "sine":
        return Sine(cfg.value, cfg.amplitude, cfg.frequency_hz, dt)
    if cfg.kind == "levels":
        return Levels(cfg.levels, cfg.dwell_s, dt)
    return Steps(cfg.value, cfg.amplitude, cfg.period_s, dt)
