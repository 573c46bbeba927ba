"""A LuGre contact on the plant under a recorded command, integrated as the continuous model
it is: what the breakaway fit (rtctl.offline.identify_breakaway) compares a ramp's count
edges with.

A slow ramp breaks a contact away through a slow passage past a fold, and the edges' timing
hangs on every small error of the integration. The plant's fixed-step scheme
(rtctl.core.plant) at two sub-steps a cycle put a drawn truth's edges 12–15 cycles late
against the converged solution (at ten sub-steps, the simulated rig's own, one cycle; at 40,
within two), and a fit with the true Fc and σ2 moved Fs, vs and σ0 to absorb it: vs 54 % low
where the edges at the truth's vs miss by under a millisecond and at ±25 % by 60 ms. An
error-controlled integrator (ODEPACK's LSODA through scipy's odeint, which steps in Fortran
and calls back only for the right-hand side) reaches the converged solution at 3–4 ms a ramp,
against 56 ms for two fixed sub-steps and 430 ms for 20 (scipy's solve_ivp, the same method
stepped in Python: 20–30 ms).

The command is held cycle by cycle; it is integrated as the straight line through the
cycles' midpoints (the hold's own mean), which costs the integrator no restart at every
cycle. Where the command jumps (the ramp stopped) the line spreads the jump over a cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import odeint

from rtctl.core.plant_model import PlantParameters

RTOL = 1e-9  # tight enough that a fit's finite differences (DIFF_STEP) see the model
ATOL = (1e-10, 1e-10, 1e-13)  # position rad, velocity rad/s, bristle deflection rad


@dataclass(frozen=True)
class LuGreContact:
    """The contact as the fit sees it, mirrored to positive (one side's levels)."""

    fs: float
    fc: float
    vs: float
    sigma0: float
    sigma1: float
    sigma2: float
    exponent: float = 2.0


def travelled(
    contact: LuGreContact,
    plant: PlantParameters,
    command: np.ndarray,
    period: float,
    cycles: int,
    stop_at: float,
) -> np.ndarray:
    """The position (rad) at each cycle's start from rest under `command` (one value a cycle,
    the last held beyond it), for `cycles` cycles or up to the first sample past `stop_at`
    rad: the contact starts at rest holding command[0] (z = u0/σ0)."""
    c, u, n = contact, command, command.size
    gain, inertia, damping = plant.input_gain, plant.inertia, plant.damping
    fs, fc, vs, s0, s1, s2, shape = c.fs, c.fc, c.vs, c.sigma0, c.sigma1, c.sigma2, c.exponent
    last = float(u[-1])

    def rhs(t: float, y: np.ndarray) -> tuple[float, float, float]:
        v, z = float(y[1]), float(y[2])
        i = t / period - 0.5  # the line through the holds. midpoints
        if i <= 0.0:
            held = float(u[0])
        elif i >= n - 1:
            held = last
        else:
            k = int(i)
            held = float(u[k]) + (float(u[k + 1]) - float(u[k])) * (i - k)
        g = fc + (fs - fc) * math.exp(-(abs(v / vs) ** shape))
        dz = v - s0 * abs(v) * z / g
        friction = s0 * z + s1 * dz + s2 * v
        return v, (gain * held - friction - damping * v) / inertia, dz

    times = np.arange(cycles + 1) * period
    position: np.ndarray = odeint(
        rhs, [0.0, 0.0, float(u[0]) / s0], times, rtol=RTOL, atol=ATOL, tfirst=True
    )[:, 0]
    crossed = np.flatnonzero(position > stop_at)
    if crossed.size:  # one sample past stop_at, no more: the rest cannot matter
        position = position[: crossed[0] + 1]
    return position
