"""A GMS contact driven from rest while every element stays stuck, in closed form.

A GMS breakaway ramp is fitted by simulating the contact from the recording's start
(identify_breakaway.BreakawaySimulator's from_start), and most of that recording is the
climb to the fitted stretch, where no element slips. There the plant of rtctl.core.plant
is linear: each stuck element's z grows by v·h a sub-step, the friction is k·N·z plus
(N·σ1 + σ2)·v, and the plant's semi-implicit step is a fixed affine map of (ω, z, x). Its
sub-steps compose into one map per cycle, and the cycles' commands drive it through
scipy.signal.lfilter: the same state as stepping the plant (to rounding) in about a
fourteenth of the time (tools/bench_breakaway.py), which the fit spends once per stiffness
it tries (17 of a slow identification's 65 s, before). Where an element could slip on the
way (its spring within twice a cycle's travel of α·Fc, the least its limit can be for
Fs ≥ Fc), there is no closed form, and the caller steps the plant instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from rtctl.config.models import GmsParams
from rtctl.core.plant_model import PlantParameters

# The cycle map's eigenvectors' condition number past which its modes are no basis
MODES_CONDITION = 1e6


@dataclass(frozen=True)
class StuckState:
    """Where the plant and its elements are after the commands (every element's z equal:
    they all started unloaded and moved with the load)."""

    position: float
    velocity: float
    friction_force: float  # over the last sub-step, as rtctl.core.plant.Plant keeps it
    z: float


@dataclass(frozen=True)
class SubStep:
    """One plant sub-step's coefficients with every element stuck."""

    h: float
    spring: float  # k·N
    implicit: float  # the plant's implicit damping, c = N·σ1 + σ2
    denominator: float  # j + h·(c + B)

    @classmethod
    def of(
        cls, plant: PlantParameters, gms: GmsParams, sigma2: float, period: float, substeps: int
    ) -> SubStep:
        h = period / substeps
        implicit = gms.elements * gms.damping + sigma2
        denominator = plant.inertia + h * (implicit + plant.damping)
        return cls(h, gms.stiffness * gms.elements, implicit, denominator)


def cycle_map(
    plant: PlantParameters,
    gms: GmsParams,
    sigma2: float,
    period: float,
    substeps: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(A, b): one cycle of `substeps` plant sub-steps on the state (ω, z, x) with every
    element stuck, s' = A·s + b·u for the cycle's command u."""
    sub = SubStep.of(plant, gms, sigma2, period, substeps)
    h, j, spring, denominator = sub.h, plant.inertia, sub.spring, sub.denominator
    # z' = z + h·ω; ω' = (j·ω + h·(b·u − k·N·z')) / (j + h·(c + B)); x' = x + h·(ω + ω')/2
    # (the friction k·N·z' + c·ω, its c·ω taken implicitly, cancels in the plant's step)
    omega = np.array([j - h * h * spring, -h * spring, 0.0]) / denominator
    step = np.array(
        [
            omega,
            [h, 1.0, 0.0],
            [0.5 * h * (1.0 + omega[0]), 0.5 * h * omega[1], 1.0],
        ]
    )
    gain = h * plant.input_gain / denominator
    drive = np.array([gain, 0.0, 0.5 * h * gain])
    a, b = np.eye(3), np.zeros(3)
    for _ in range(substeps):
        a, b = step @ a, step @ b + drive
    return a, b


@dataclass(frozen=True)
class StuckTrajectory:
    """The plant driven from rest, its elements unloaded, with every element held stuck:
    the state (ω, z, x) after each of `commands` (index n after command n), and how far
    each cycle can carry the elements' springs (`reach`). Where an element's least limit
    lies beyond a cycle's reach, the trajectory is the plant's own there (to rounding)."""

    commands: np.ndarray
    omega: np.ndarray
    z: np.ndarray
    x: np.ndarray
    sub: SubStep
    plant: PlantParameters
    # the most |z| any sub-step of cycles 0..n can reach: |z| at either end of a cycle and
    # twice a cycle's travel at the fastest ω (ω's peaks inside a cycle), running maximum
    reach: np.ndarray
    speed: float  # the fastest |ω| anywhere on it

    def stuck_for(self, least_limit: float) -> int:
        """How many of the commands every element surely holds stuck through, where the
        least of the elements' slip limits (α_i·g(v)/k, as z) is `least_limit`."""
        return int(np.searchsorted(self.reach, least_limit, side="left"))

    def state(self, n: int) -> StuckState:
        """The state after the first `n` commands."""
        if n == 0:
            return StuckState(0.0, 0.0, 0.0, 0.0)
        # the last sub-step's friction, as the plant keeps it: k·N·z at its end and c·ω at
        # its start, that ω solved from the sub-step's own update of ω
        sub, plant = self.sub, self.plant
        w, z_end = float(self.omega[n - 1]), float(self.z[n - 1])
        torque = plant.input_gain * float(self.commands[n - 1])
        before = (w * sub.denominator - sub.h * (torque - sub.spring * z_end)) / plant.inertia
        force = sub.spring * z_end + sub.implicit * before
        return StuckState(float(self.x[n - 1]), w, force, z_end)


def stuck_trajectory(
    plant: PlantParameters,
    gms: GmsParams,
    sigma2: float,
    commands: np.ndarray,
    period: float,
    substeps: int,
) -> StuckTrajectory | None:
    """The plant's states under `commands` with every element stuck, by the cycle map's
    modes; None where the modes are no basis (they nearly coincide)."""
    a, b = cycle_map(plant, gms, sigma2, period, substeps)
    # by the cycle map's modes, each a first-order recursion q[n+1] = λ·q[n] + β·u[n]:
    # well conditioned where the transfer function's polynomial (roots at 1 and near it)
    # lost seven digits in a test against the plant
    eigenvalues, vectors = np.linalg.eig(a)
    if np.linalg.cond(vectors) > MODES_CONDITION:
        return None  # a critically damped contact
    betas = np.linalg.solve(vectors, b.astype(complex))
    states = np.zeros((3, commands.size))
    for lam, beta, vector in zip(eigenvalues, betas, vectors.T, strict=True):
        if lam.imag < 0.0:
            continue  # its conjugate's mode carries it
        if lam.imag == 0.0:
            mode = lfilter([beta.real], [1.0, -lam.real], commands)
            states += np.outer(vector.real, mode)
        else:  # with its conjugate: twice the real part
            mode = lfilter([beta], [1.0, -lam], commands)
            states += 2.0 * (np.outer(vector, mode)).real
    omega, z, x = states
    speed = float(np.max(np.abs(omega))) if omega.size else 0.0
    size = np.abs(z)
    ends = np.maximum(size, np.concatenate([[0.0], size[:-1]]))  # cycle n: from z[n-1] to z[n]
    reach = np.maximum.accumulate(ends + 2.0 * period * speed) if z.size else z
    sub = SubStep.of(plant, gms, sigma2, period, substeps)
    return StuckTrajectory(commands, omega, z, x, sub, plant, reach, speed)


def stuck_approach(
    plant: PlantParameters,
    gms: GmsParams,
    sigma2: float,
    fc: float,
    commands: np.ndarray,
    period: float,
    substeps: int,
) -> StuckState | None:
    """The plant's state after holding each of `commands` for a cycle, from rest with the
    elements unloaded, where no element can slip on the way; None where one could (its
    spring within a cycle's travel of its least limit, α_i·Fc)."""
    if commands.size == 0:
        return StuckState(0.0, 0.0, 0.0, 0.0)
    path = stuck_trajectory(plant, gms, sigma2, commands, period, substeps)
    least = min(gms.alphas()) * fc / gms.stiffness
    if path is None or path.stuck_for(least) < commands.size:
        return None
    return path.state(commands.size)
