"""Velocity estimators for an encoder read once a cycle, behind one protocol.

Each is a small class with explicit state, stepped by the loop with the measured position in
counts (unwrapped), the interval since the previous sample (the drive's, so a stall or lost
frames are accounted for), the command applied over that interval and the friction the
observer estimated for it (both in command units):

    reset(counts, velocity)                    # from the first valid reading
    update(counts, dt, command, friction) -> velocity

- `difference`: counts differenced over the interval. Exact for a constant velocity; its noise
  is one count per interval, 1.53 rad/s at 4 096 counts/rev and 1 kHz.
- `pll`: a critically damped tracking loop, θ̂' = v̂ + 2ω(θ − θ̂), v̂' = ω²(θ − θ̂) (ODrive's
  form, kp = 2ω, ki = ω²): the estimate is the true velocity through ω²/(s + ω)². Zero
  steady-state error at constant velocity; a ramp of the velocity (acceleration a) lags by
  2a/ω; at ω the gain is 1/2.
- `model`: a Luenberger observer of (θ, v, d) on the plant J·v' = b·(u − F̂) − B·v − J·d, with d
  the acceleration the model misses (friction error, load), its three poles at −ω. The command
  and the friction estimate carry what the model knows, so the estimate does not lag it; only
  what the model misses is paid for in bandwidth. Same closed forms as the PLL (type 2).

The bandwidth ω is a setting; by default it is derived from the resolution, the rate and the
plant (`default_bandwidth`).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from rtctl.core.plant_model import PlantParameters


class VelocityEstimator(Protocol):
    bandwidth: float  # rad/s; inf for an estimate with no lag to speak of (differencing)

    def reset(self, counts: int, velocity: float) -> None: ...

    def update(self, counts: int, dt: float, command: float, friction: float) -> float: ...


class DifferenceEstimator:
    bandwidth = math.inf  # a sample's difference: no lag beyond half a period

    def __init__(self, rad_per_count: float) -> None:
        self.rad_per_count = rad_per_count
        self.counts = 0
        self.velocity = 0.0

    def reset(self, counts: int, velocity: float) -> None:
        self.counts, self.velocity = counts, velocity

    def update(self, counts: int, dt: float, command: float, friction: float) -> float:
        if dt > 0.0:
            self.velocity = (counts - self.counts) * self.rad_per_count / dt
        self.counts = counts
        return self.velocity


class PllEstimator:
    """Discretised as the drives do it: predict over dt, then correct by the position error.
    Counts are kept as an integer offset from the reset so the position stays exact. An
    interval longer than `max_step` (a stall, lost samples) is stepped in pieces no longer
    than it, the position taken as moving evenly between the two samples: one long step at
    ω·dt > 1 would overshoot and ring, and report a velocity the plant never had."""

    def __init__(self, rad_per_count: float, bandwidth: float, max_step: float = 1e-3) -> None:
        self.rad_per_count = rad_per_count
        self.bandwidth = bandwidth
        self.kp = 2.0 * bandwidth
        self.ki = bandwidth * bandwidth
        self.max_step = max_step
        self.origin = 0
        self.last = 0.0  # the last measured position, rad from the origin
        self.position = 0.0  # the estimate, rad from the origin
        self.velocity = 0.0

    def reset(self, counts: int, velocity: float) -> None:
        self.origin, self.last, self.position, self.velocity = counts, 0.0, 0.0, velocity

    def update(self, counts: int, dt: float, command: float, friction: float) -> float:
        measured = (counts - self.origin) * self.rad_per_count
        steps = math.ceil(dt / self.max_step - 1e-9) if dt > self.max_step else 1
        h = dt / steps
        kp, ki = self.kp, self.ki
        start, position, velocity = self.last, self.position, self.velocity
        for i in range(1, steps + 1):
            target = start + (measured - start) * i / steps if steps > 1 else measured
            position += h * velocity
            error = target - position
            position += h * kp * error
            velocity += h * ki * error
        self.last, self.position, self.velocity = measured, position, velocity
        return velocity


def _discrete(plant: PlantParameters, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of x = (θ, v, d) with input b·(u − F̂)."""
    from scipy.linalg import expm  # here, not at the top: 0.25 s of every run's start

    j = plant.inertia
    a = np.array([[0.0, 1.0, 0.0], [0.0, -plant.damping / j, -1.0], [0.0, 0.0, 0.0]])
    b = np.array([0.0, plant.input_gain / j, 0.0])
    block = np.zeros((4, 4))
    block[:3, :3], block[:3, 3] = a, b
    phi = expm(block * h)
    return phi[:3, :3], phi[:3, 3]


def _observer_gain(a: np.ndarray, pole: float, disturbance_pole: float | None = None) -> np.ndarray:
    """Gain L of the current estimator x⁺ = x⁻ + L·(θ − C·x⁻), x⁻ = A·x + B·u, that puts the
    three poles of its error dynamics, (I − L·C)·A, at `pole` (Ackermann's formula on the
    pair (A, C·A))."""
    c = np.array([[1.0, 0.0, 0.0]])
    ca = c @ a
    observability = np.vstack([ca, ca @ a, ca @ a @ a])
    eye = np.eye(3)
    dpole = pole if disturbance_pole is None else disturbance_pole
    characteristic = (a - pole * eye) @ (a - pole * eye) @ (a - dpole * eye)
    gain: np.ndarray = characteristic @ np.linalg.solve(observability, eye[:, 2])
    return gain


class ModelEstimator:
    def __init__(
        self,
        rad_per_count: float,
        bandwidth: float,
        plant: PlantParameters,
        period_s: float,
        disturbance_ratio: float = 1.0,
    ) -> None:
        self.rad_per_count = rad_per_count
        self.bandwidth = bandwidth
        self.period = period_s
        a, b = _discrete(plant, period_s)
        gain = _observer_gain(
            a,
            math.exp(-bandwidth * period_s),
            math.exp(-bandwidth * disturbance_ratio * period_s),
        )
        # Straight-line coefficients: this runs every cycle (a[0][0] is 1: x integrates v).
        # Typed here: numpy's tolist() is Any, and the compiled attributes are floats.
        rows: list[list[float]] = a.tolist()
        inputs: list[float] = b.tolist()
        gains: list[float] = gain.tolist()
        (_, self.a01, self.a02), (_, self.a11, self.a12), _ = rows
        self.b0, self.b1, _ = inputs
        self.l0, self.l1, self.l2 = gains
        self.origin = 0
        self.position = 0.0
        self.velocity = 0.0
        self.disturbance = 0.0

    def reset(self, counts: int, velocity: float) -> None:
        self.origin, self.position, self.velocity, self.disturbance = counts, 0.0, velocity, 0.0

    def update(self, counts: int, dt: float, command: float, friction: float) -> float:
        u = command - friction
        # Predict over the interval in whole periods (a stall or lost samples are several).
        steps = max(1, round(dt / self.period)) if dt > 0.0 else 0
        x, v, d = self.position, self.velocity, self.disturbance
        for _ in range(steps):
            x, v = (
                x + self.a01 * v + self.a02 * d + self.b0 * u,
                self.a11 * v + self.a12 * d + self.b1 * u,
            )
        error = (counts - self.origin) * self.rad_per_count - x
        self.position = x + self.l0 * error
        self.velocity = v + self.l1 * error
        self.disturbance = d + self.l2 * error
        return self.velocity


# The default bandwidth, from the resolution, the rate and the plant:
# - noise: a second-order tracker of bandwidth ω fed quantisation noise of variance q²/12 each
#   period T passes a velocity noise of about q·ω^1.5·√T; holding that to NOISE_SHARE of one
#   count per period (q/T) gives ω = (NOISE_SHARE·q/T / (q·√T))^(2/3) scaled per count size
#   below. Finer encoders and faster rates afford faster estimates.
# - the loop: an estimate slower than the loop it feeds adds lag the loop pays for in phase;
#   the estimate is kept LOOP_MARGIN times faster than the loop's crossover or more,
#   (b·kp + B)/J for a PI on the plant J·v' = b·u − B·v.
# - the rate: ω·T stays at or below MAX_BANDWIDTH_PERIODS, well inside discrete stability.
# NOISE_SHARE, per estimator, was chosen by sweeping the bandwidth in the paper scenario at
# 4 096 and 65 536 counts (the model carries what it knows, so it needs less bandwidth for
# the same lag; the PLL pays its lag in full and wants more).
NOISE_SHARE = {"pll": 0.017, "model": 0.0022}
LOOP_MARGIN = {"pll": 3.0, "model": 2.0}  # the model's prediction needs less lead
MAX_BANDWIDTH_PERIODS = 0.25


def loop_bandwidth(plant: PlantParameters, kp: float) -> float:
    """The crossover of a proportional velocity loop on the plant, rad/s."""
    return (plant.input_gain * kp + plant.damping) / plant.inertia


def default_bandwidth(kind: str, rad_per_count: float, period_s: float, loop: float = 0.0) -> float:
    """ω (rad/s) for an estimator when the config names none; `loop` the loop's crossover."""
    # ω^1.5 = NOISE_SHARE / (T^1.5 · q_mrad): q in mrad, so one rule spans 4 096 to 2^22.
    noise = (NOISE_SHARE[kind] / (rad_per_count * 1e3)) ** (2.0 / 3.0) / period_s
    return float(min(max(noise, LOOP_MARGIN[kind] * loop), MAX_BANDWIDTH_PERIODS / period_s))


def make_estimator(
    source: str,
    bandwidth_hz: float | None,
    rad_per_count: float,
    period_s: float,
    plant: PlantParameters,
    disturbance_ratio: float = 1.0,
    loop: float = 0.0,
) -> VelocityEstimator | None:
    """The estimator `encoder.velocity_source` names; None for the drive's own velocity."""
    if source == "device":
        return None
    if source in ("difference", "position"):
        return DifferenceEstimator(rad_per_count)
    omega = (
        2.0 * math.pi * bandwidth_hz
        if bandwidth_hz is not None
        else default_bandwidth(source, rad_per_count, period_s, loop)
    )
    if source == "pll":
        return PllEstimator(rad_per_count, omega, period_s)
    return ModelEstimator(rad_per_count, omega, plant, period_s, disturbance_ratio)
