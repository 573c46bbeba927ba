"""A LuGre contact on the plant under a recorded command, integrated as the continuous model
it is: what the breakaway fit (rtctl.offline.identify_breakaway) compares a ramp's count
edges with.

A slow ramp breaks a contact away through a slow passage past a fold, and the edges' timing
hangs on every small error of the integration. The plant's fixed-step scheme
(rtctl.core.plant) at two sub-steps a cycle put a drawn truth's edges 12–15 cycles late
against the converged solution (at ten sub-steps, the simulated rig's own, one cycle; at 40,
within two), and a fit with the true Fc and σ2 moved Fs, vs and σ0 to absorb it: vs 54 % low
where the edges at the truth's vs miss by under a millisecond and at ±25 % by 60 ms. So the
contact is integrated with error control, to the tolerances below.

By Dormand and Prince's explicit 5(4) pair with its quartic dense output (Hairer, Nørsett
and Wanner, Solving ODEs I, II.4–II.6; scipy's RK45 uses the same tableau), written here
rather than called from scipy because a fit calls it thousands of times and every library
integrator calls a Python right-hand side per stage: ODEPACK's LSODA through odeint spent
6.3 ms a ramp, 2.5 µs a call, almost all of it in the call. This module is compiled with the
hot path (rtctl.native), where a ramp costs a fraction of a millisecond, and it stops at the
first sample past the last edge instead of integrating the ramp's whole horizon. The ramps
a fit tries are not stiff (the bristles' mode is tens of rad/s and the slip that follows
breakaway is stopped short); a candidate so stiff that the explicit steps shrink below
MIN_STEP_SHARE of a cycle (a stiffness of 10⁶ sliding fast) is handed, from where it got
to, to LSODA, which switches to implicit steps when it needs them.

The command is held cycle by cycle; it is integrated as the straight line through the
cycles' midpoints (the hold's own mean), which costs the integrator no restart at every
cycle. Where the command jumps (the ramp stopped) the line spreads the jump over a cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from scipy.integrate import odeint

from rtctl.config import FrictionParams
from rtctl.core.plant_model import PlantParameters
from rtctl.friction.models import LuGreFriction

RTOL: Final = 1e-9  # tight enough that a fit's finite differences (DIFF_STEP) see the model
ATOL: Final = (1e-10, 1e-10, 1e-13)  # position rad, velocity rad/s, bristle deflection rad
MIN_STEP_SHARE: Final = 0.01  # explicit steps below this share of a cycle: stiff, to LSODA
# A command that close to Fs is not crept under (the load is breaking away): the start's
# velocity is kept finite, at most 20× the bristles' deflection rate.
CREEP_SHARE_LEAST: Final = 0.05
SAFETY: Final = 0.9  # the step-size controller's, as in scipy's RK45
SHRINK_MOST: Final = 0.2
GROW_MOST: Final = 10.0

# Dormand–Prince 5(4): the stages' nodes and weights, the 5th-order solution's weights, the
# error estimate's (5th minus 4th order) and the dense output's quartic (its rows: stages).
C2: Final = 1 / 5
C3: Final = 3 / 10
C4: Final = 4 / 5
C5: Final = 8 / 9
A21: Final = 1 / 5
A31: Final = 3 / 40
A32: Final = 9 / 40
A41: Final = 44 / 45
A42: Final = -56 / 15
A43: Final = 32 / 9
A51: Final = 19372 / 6561
A52: Final = -25360 / 2187
A53: Final = 64448 / 6561
A54: Final = -212 / 729
A61: Final = 9017 / 3168
A62: Final = -355 / 33
A63: Final = 46732 / 5247
A64: Final = 49 / 176
A65: Final = -5103 / 18656
B1: Final = 35 / 384
B3: Final = 500 / 1113
B4: Final = 125 / 192
B5: Final = -2187 / 6784
B6: Final = 11 / 84
E1: Final = -71 / 57600
E3: Final = 71 / 16695
E4: Final = -71 / 1920
E5: Final = 17253 / 339200
E6: Final = -22 / 525
E7: Final = 1 / 40
P1: Final = (1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432)
P3: Final = (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799)
P4: Final = (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072)
P5: Final = (
    0.0,
    127303824393 / 49829197408,
    -318862633887 / 49829197408,
    701980252875 / 199316789632,
)
P6: Final = (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844)
P7: Final = (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423)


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


class _Dynamics:
    """The load's acceleration and the bristles' deflection rate at (t, v, z), on the
    friction models' own static curve (LuGreFriction.g)."""

    def __init__(
        self, contact: LuGreContact, plant: PlantParameters, command: list[float], period: float
    ) -> None:
        c = contact
        self.curve = LuGreFriction(
            FrictionParams(
                fs=c.fs,
                fc=c.fc,
                vs=c.vs,
                sigma0=c.sigma0,
                sigma1=c.sigma1,
                sigma2=c.sigma2,
                stribeck_exponent=c.exponent,
            )
        )
        self.sigma0, self.sigma1, self.sigma2 = c.sigma0, c.sigma1, c.sigma2
        self.gain, self.inertia, self.damping = plant.input_gain, plant.inertia, plant.damping
        self.command = command
        self.per_period = 1.0 / period

    def held(self, t: float) -> float:
        """The command at t: the line through the holds' midpoints."""
        u = self.command
        i = t * self.per_period - 0.5
        if i <= 0.0:
            return u[0]
        if i >= len(u) - 1:
            return u[-1]
        k = int(i)
        return u[k] + (u[k + 1] - u[k]) * (i - k)

    def slope(self, t: float, v: float, z: float) -> tuple[float, float]:
        dz = v - self.sigma0 * abs(v) * z / self.curve.g(v)
        friction = self.sigma0 * z + self.sigma1 * dz + self.sigma2 * v
        return (self.gain * self.held(t) - friction - self.damping * v) / self.inertia, dz

    def rhs(self, y: np.ndarray, t: float) -> tuple[float, float, float]:
        """odeint's right-hand side."""
        v, z = float(y[1]), float(y[2])
        a, dz = self.slope(t, v, z)
        return v, a, dz


def travelled(
    contact: LuGreContact,
    plant: PlantParameters,
    command: np.ndarray,
    period: float,
    cycles: int,
    stop_at: float,
    rate: float = 0.0,
) -> np.ndarray:
    """The position (rad) at each cycle's start under `command` (one value a cycle, the last
    held beyond it), for `cycles` cycles or up to the first sample past `stop_at` rad: the
    contact starts stuck holding command[0], creeping as the command rose before at `rate`
    (creeping; 0: at rest, z = u0/σ0)."""
    model = _Dynamics(contact, plant, command.tolist(), period)
    out = [0.0]
    v, z = creeping(contact, float(command[0]), rate)
    t, x = 0.0, 0.0
    a1, d1 = model.slope(t, v, z)
    end = cycles * period
    h = period
    k = 1  # the next sample's cycle
    while k <= cycles:
        if h < MIN_STEP_SHARE * period:
            return _stiff_rest(model, out, (t, x, v, z), k, cycles, period, stop_at)
        last = t + h >= end
        if last:
            h = end - t
        # the stages: each (velocity, acceleration, deflection rate)
        v2, z2 = v + h * A21 * a1, z + h * A21 * d1
        a2, d2 = model.slope(t + C2 * h, v2, z2)
        v3 = v + h * (A31 * a1 + A32 * a2)
        z3 = z + h * (A31 * d1 + A32 * d2)
        a3, d3 = model.slope(t + C3 * h, v3, z3)
        v4 = v + h * (A41 * a1 + A42 * a2 + A43 * a3)
        z4 = z + h * (A41 * d1 + A42 * d2 + A43 * d3)
        a4, d4 = model.slope(t + C4 * h, v4, z4)
        v5 = v + h * (A51 * a1 + A52 * a2 + A53 * a3 + A54 * a4)
        z5 = z + h * (A51 * d1 + A52 * d2 + A53 * d3 + A54 * d4)
        a5, d5 = model.slope(t + C5 * h, v5, z5)
        v6 = v + h * (A61 * a1 + A62 * a2 + A63 * a3 + A64 * a4 + A65 * a5)
        z6 = z + h * (A61 * d1 + A62 * d2 + A63 * d3 + A64 * d4 + A65 * d5)
        a6, d6 = model.slope(t + h, v6, z6)
        x7 = x + h * (B1 * v + B3 * v3 + B4 * v4 + B5 * v5 + B6 * v6)
        v7 = v + h * (B1 * a1 + B3 * a3 + B4 * a4 + B5 * a5 + B6 * a6)
        z7 = z + h * (B1 * d1 + B3 * d3 + B4 * d4 + B5 * d5 + B6 * d6)
        a7, d7 = model.slope(t + h, v7, z7)
        ex = h * (E1 * v + E3 * v3 + E4 * v4 + E5 * v5 + E6 * v6 + E7 * v7)
        ev = h * (E1 * a1 + E3 * a3 + E4 * a4 + E5 * a5 + E6 * a6 + E7 * a7)
        ez = h * (E1 * d1 + E3 * d3 + E4 * d4 + E5 * d5 + E6 * d6 + E7 * d7)
        sx = ATOL[0] + RTOL * max(abs(x), abs(x7))
        sv = ATOL[1] + RTOL * max(abs(v), abs(v7))
        sz = ATOL[2] + RTOL * max(abs(z), abs(z7))
        # math.pow for ** (rtctl.friction.models.FrictionModel.g: the same bits, unboxed)
        error = math.sqrt(
            (math.pow(ex / sx, 2.0) + math.pow(ev / sv, 2.0) + math.pow(ez / sz, 2.0)) / 3.0
        )
        if error > 1.0:
            h *= max(SHRINK_MOST, SAFETY * math.pow(error, -0.2))
            continue
        # accepted: the samples the step passed, from the dense output's quartic in position
        q0 = P1[0] * v
        q1 = P1[1] * v + P3[1] * v3 + P4[1] * v4 + P5[1] * v5 + P6[1] * v6 + P7[1] * v7
        q2 = P1[2] * v + P3[2] * v3 + P4[2] * v4 + P5[2] * v5 + P6[2] * v6 + P7[2] * v7
        q3 = P1[3] * v + P3[3] * v3 + P4[3] * v4 + P5[3] * v5 + P6[3] * v6 + P7[3] * v7
        while k <= cycles and (k * period <= t + h or (last and k == cycles)):
            s = min((k * period - t) / h, 1.0)
            sample = x + h * s * (q0 + s * (q1 + s * (q2 + s * q3)))
            out.append(sample)
            k += 1
            if sample > stop_at:  # one sample past stop_at, no more: the rest cannot matter
                return np.array(out)
        t, x, v, z, a1, d1 = t + h, x7, v7, z7, a7, d7
        h *= GROW_MOST if error == 0.0 else min(GROW_MOST, SAFETY * math.pow(error, -0.2))
    return np.array(out)


def creeping(contact: LuGreContact, command: float, rate: float) -> tuple[float, float]:
    """The velocity and deflection of a contact stuck under a command rising at `rate`: the
    force follows the command (σ0·ż = u̇, σ0·z = u − σ1·ż − σ2·v), and the load moves
    faster than the bristles deflect, by LuGre's 1/(1 − σ0·z/g) (g at rest: Fs). A recorded
    ramp creeps so long after its start rang out; started from rest instead, a lightly
    damped contact rings by v/ω, a tenth of a count at 65 536 counts, and the breakaway fit
    damped the bristles to quench a ringing the rig never had (bristle damping ratios of
    0.11-0.14 written as 0.33-0.64, outside their intervals; 0.14-0.17 from the creep)."""
    deflecting = max(rate, 0.0) / contact.sigma0
    z = (command - contact.sigma1 * deflecting) / contact.sigma0
    share = 1.0 - max(contact.sigma0 * z, 0.0) / contact.fs
    v = deflecting / max(share, CREEP_SHARE_LEAST)
    return v, z - contact.sigma2 * v / contact.sigma0


def _stiff_rest(
    model: _Dynamics,
    out: list[float],
    state: tuple[float, float, float, float],
    k: int,
    cycles: int,
    period: float,
    stop_at: float,
) -> np.ndarray:
    """The samples from cycle k on by LSODA, from `state` (t, x, v, z) where the explicit
    steps got too small: `out` and them, up to the first past `stop_at`."""
    t, x, v, z = state
    times = np.concatenate([[t], np.arange(k, cycles + 1) * period])
    rest = odeint(model.rhs, [x, v, z], times, rtol=RTOL, atol=ATOL)[1:, 0]
    position = np.concatenate([np.array(out), rest])
    crossed = np.flatnonzero(position > stop_at)
    if crossed.size:
        position = position[: crossed[0] + 1]
    return position
