"""Reference velocities, one sample per control cycle.

They live in rtctl, not sim/, because the rig needs them as much as the simulation: the paper's
filtered-noise scenario is run on the real test-bed too.

`filtered-noise` is the paper's v_d = H(s)·w with H(s) = (1/40)·s²/(s + 0.2)⁴ and w white noise
of two-sided spectral density 1. With w held over each step h, its samples are N(0, 1/h) (a
unit-variance draw per sample would scale the intensity by h), and H is discretised by
zero-order hold, which is exact for a held input. The filter is run through `warmup_s` of noise
first, so the run starts from a (numerically) stationary state.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from rtctl.config import ReferenceConfig

NOISE_GAIN = 1.0 / 40.0
NOISE_POLE = 0.2
BLOCK = 4096


class Reference(Protocol):
    def next(self) -> float:
        """The reference for the next cycle (the first call gives t = 0)."""

    def initial(self) -> float:
        """The value at t = 0, without consuming it."""


def noise_filter() -> tuple[np.ndarray, np.ndarray]:
    """H(s) as (numerator, denominator) in descending powers of s."""
    den = np.poly([-NOISE_POLE] * 4)
    return np.array([NOISE_GAIN, 0.0, 0.0]), den


class FilteredNoise:
    def __init__(self, seed: int, dt: float, warmup_s: float) -> None:
        from scipy import signal

        num, den = noise_filter()
        numd, dend, _ = signal.cont2discrete((num, den), dt, method="zoh")
        self._b = np.ravel(numd)
        self._a = np.ravel(dend)
        self._lfilter = signal.lfilter
        self._rng = np.random.default_rng(seed)
        self._scale = 1.0 / math.sqrt(dt)
        self._zi = np.zeros(max(len(self._a), len(self._b)) - 1)
        for _ in range(math.ceil(warmup_s / dt / BLOCK)):
            self._block()
        self._buffer = self._block()
        self._index = 0

    def _block(self) -> list[float]:
        w = self._rng.standard_normal(BLOCK) * self._scale
        y, self._zi = self._lfilter(self._b, self._a, w, zi=self._zi)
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


class Constant:
    def __init__(self, value: float) -> None:
        self.value = value

    def initial(self) -> float:
        return self.value

    def next(self) -> float:
        return self.value


class Sine:
    def __init__(self, offset: float, amplitude: float, frequency_hz: float, dt: float) -> None:
        self.offset, self.amplitude = offset, amplitude
        self.step = 2.0 * math.pi * frequency_hz * dt
        self.k = 0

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

    def initial(self) -> float:
        level = 1.0 if (self.k // self.cycles_per_level) % 2 == 0 else -1.0
        return self.offset + self.amplitude * level

    def next(self) -> float:
        value = self.initial()
        self.k += 1
        return value


def make_reference(cfg: ReferenceConfig, dt: float) -> Reference:
    if cfg.kind == "filtered-noise":
        return FilteredNoise(cfg.seed, dt, cfg.warmup_s)
    if cfg.kind == "constant":
        return Constant(cfg.value)
    if cfg.kind == "sine":
        return Sine(cfg.value, cfg.amplitude, cfg.frequency_hz, dt)
    return Steps(cfg.value, cfg.amplitude, cfg.period_s, dt)
