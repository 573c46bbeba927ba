"""Friction models with explicit state, integrated by stable exact updates over a step.

Each model advances its state over a step h with the velocity v held and returns the friction
force for that step. The bristle states are stiff next to a small inertia, so no model uses
explicit Euler on them: over a step with v held, every bristle law here is the linear ODE
ż = a − b·z, whose exact solution is stable at any h (`relax`).

Plants also pass `stop_force`, the friction that would bring the velocity to exactly zero at the
end of the step; only the static model, which has no state to hold it still, uses it (Karnopp's
stick band).

Every model's static curve is `FrictionModel.g`: the paper's g(v) = Fc + (Fs − Fc)·exp(−(v/vs)²)
by default, and what a real contact may have instead: levels that differ by direction (Fc−,
Fs− for v < 0), another Stribeck exponent δ in exp(−|v/vs|^δ), and a factor on the levels
(`level`) that a slow drift moves (`DriftingFriction`, the simulated rig's warm-up).
"""

from __future__ import annotations

import math

from rtctl.config import FrictionConfig, FrictionParams


def relax(z: float, a: float, b: float, h: float) -> float:
    """Exact solution after h of ż = a − b·z (b ≥ 0) with a and b held."""
    bh = b * h
    if bh < 1e-12:
        return z + a * h
    z_inf = a / b
    return z_inf + (z - z_inf) * math.exp(-bh)


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


class FrictionModel:
    """The base of every model. A base class rather than a Protocol: compiled
    (tools/build_native.py), a plant's ten `step` calls a cycle are then direct C calls with
    unboxed floats instead of Python method calls."""

    def __init__(self) -> None:
        # ∂F/∂v that a plant may treat implicitly (the stiff damping in the bristle law).
        self.implicit_damping = 0.0
        # The static curve (`g`); a model without one never reads it.
        self.fs = self.fc = self.fs_negative = self.fc_negative = 0.0
        self.vs, self.exponent = 1.0, 2.0
        self.level = 1.0  # the factor a drift puts on the friction levels

    def _curve(self, p: FrictionParams) -> None:
        self.fs, self.fc, self.vs, self.exponent = p.fs, p.fc, p.vs, p.stribeck_exponent
        self.fs_negative = p.fs if p.fs_negative is None else p.fs_negative
        self.fc_negative = p.fc if p.fc_negative is None else p.fc_negative

    def g(self, v: float) -> float:
        """level·(Fc + (Fs − Fc)·exp(−|v/vs|^δ)), with v < 0 the negative side's Fc and Fs."""
        if v < 0.0:
            fs, fc = self.fs_negative, self.fc_negative
        else:
            fs, fc = self.fs, self.fc
        r = abs(v) / self.vs
        # math.pow, not **: compiled, ** on floats boxes both through Python's number
        # protocol, math.pow is the C library's pow that ** calls in the end (same bits)
        shape = r * r if self.exponent == 2.0 else math.pow(r, self.exponent)
        return self.level * (fc + (fs - fc) * math.exp(-shape))

    def breakaway(self, force: float) -> float:
        """The static friction a force of this sign has to overcome from rest."""
        return self.level * (self.fs if force >= 0.0 else self.fs_negative)

    def reset(self, velocity: float) -> None:
        """Put the state where a long run at this constant velocity would leave it."""
        raise NotImplementedError

    def step(self, v: float, h: float, stop_force: float, injection: float = 0.0) -> float:
        """Advance over h with v held; return the friction force over the step.

        `injection` is added to every bristle rate: an observer's correction term (0 in a
        plant)."""
        raise NotImplementedError


class NoFriction(FrictionModel):
    def reset(self, velocity: float) -> None:
        pass

    def step(self, v: float, h: float, stop_force: float, injection: float = 0.0) -> float:
        return 0.0


class StaticFriction(FrictionModel):
    """Coulomb + viscous + Stribeck, F = sgn(v)·g(v) + σ2·v, with Karnopp stiction.

    At rest (or about to cross zero within the step) the contact holds any force up to Fs;
    beyond that it breaks away.
    """

    def __init__(self, p: FrictionParams) -> None:
        super().__init__()
        self._curve(p)
        self.sigma2 = p.sigma2

    def reset(self, velocity: float) -> None:
        pass  # no state: whether it sticks is decided afresh each step

    def step(self, v: float, h: float, stop_force: float, injection: float = 0.0) -> float:
        sliding = _sign(v) * self.g(v) + self.sigma2 * v
        # Sticking when at rest, or when the sliding force would carry v through zero.
        crossing = v == 0.0 or (stop_force - sliding) * v < 0.0
        held = self.breakaway(stop_force)
        if crossing and abs(stop_force) <= held:
            return stop_force
        if v == 0.0:
            return math.copysign(held, stop_force)  # breakaway
        return sliding


class LuGreFriction(FrictionModel):
    """LuGre: ż = v − σ0·|v|/g(v)·z, F = σ0·z + σ1·ż + σ2·v (ż averaged over the step)."""

    def __init__(self, p: FrictionParams) -> None:
        super().__init__()
        self._curve(p)
        self.sigma0, self.sigma1, self.sigma2 = p.sigma0, p.sigma1, p.sigma2
        self.implicit_damping = p.sigma1 + p.sigma2
        self.z = 0.0
        # The paper's curve, the same both ways: step's arithmetic written out for it.
        self.symmetric_square = (
            self.exponent == 2.0 and self.fs == self.fs_negative and self.fc == self.fc_negative
        )

    def steady_z(self, v: float) -> float:
        return _sign(v) * self.g(v) / self.sigma0

    def reset(self, velocity: float) -> None:
        self.z = self.steady_z(velocity)

    def step(self, v: float, h: float, stop_force: float, injection: float = 0.0) -> float:
        # g() (for the paper's curve) and relax() written out: this runs once per plant
        # sub-step, ten times a cycle, and the two calls cost more than the arithmetic.
        z0 = self.z
        sigma0 = self.sigma0
        if self.symmetric_square:
            r = v / self.vs
            g = self.level * (self.fc + (self.fs - self.fc) * math.exp(-r * r))
        else:
            g = self.g(v)
        b = sigma0 * abs(v) / g
        a = v + injection
        bh = b * h
        if bh < 1e-12:
            z1 = z0 + a * h
        else:
            z_inf = a / b
            z1 = z_inf + (z0 - z_inf) * math.exp(-bh)
        self.z = z1
        return sigma0 * z1 + self.sigma1 * (z1 - z0) / h + self.sigma2 * v


class GmsFriction(FrictionModel):
    """Generalised Maxwell-slip: N elements, each stuck (ż = v) or slipping toward α·g(v)/k.

    An element slips once its spring force reaches α_i·g(v) and sticks again only when the
    velocity reverses; the flag is tracked rather than read off |z| (which chatters), and z is
    clamped at the limit where the element starts to slip.
    """

    def __init__(self, p: FrictionParams) -> None:
        super().__init__()
        self._curve(p)
        self.sigma2 = p.sigma2
        g = p.gms
        n = g.elements
        self.alphas = list(g.alphas())
        self.k = g.stiffness
        self.sigma1 = g.damping
        self.c = g.attraction
        self.implicit_damping = n * g.damping + p.sigma2
        self.z = [0.0] * n
        self.slipping = [False] * n
        self.direction = [0.0] * n  # sign of v when the element started to slip

    def reset(self, velocity: float) -> None:
        s = _sign(velocity)
        g = self.g(velocity)
        for i, alpha in enumerate(self.alphas):
            self.z[i] = s * alpha * g / self.k
            self.slipping[i] = s != 0.0
            self.direction[i] = s

    def load(self, z: float) -> None:
        """Every element stuck at z."""
        for i in range(len(self.z)):
            self.z[i], self.slipping[i] = z, False

    def step(self, v: float, h: float, stop_force: float, injection: float = 0.0) -> float:
        g = self.g(v)
        s = _sign(v)
        k, c = self.k, self.c
        z, slipping, direction = self.z, self.slipping, self.direction
        spring = 0.0
        rate = 0.0
        for i, alpha in enumerate(self.alphas):
            z0 = z[i]
            limit = alpha * g / k
            if slipping[i] and direction[i] * v <= 0.0:
                slipping[i] = False  # velocity reversed (or stopped): the element sticks
            if slipping[i]:
                z1 = relax(z0, s * c + injection, c * k / (alpha * g), h)
            else:
                z1 = z0 + (v + injection) * h
                if z1 * s >= limit:
                    z1 = s * limit
                    slipping[i] = True
                    direction[i] = s
            z[i] = z1
            spring += z1
            rate += z1 - z0
        return k * spring + self.sigma1 * rate / h + self.sigma2 * v


class EqualGmsFriction(FrictionModel):
    """GMS of N equal elements from one state: what GmsFriction computes for elements of
    equal shares that start alike (they then stay alike, every input being the same), with
    one element's update where GmsFriction makes N. A GMS ramp's fit simulates such a
    contact thousands of times (rtctl.offline.identify_gms_ramp, whose elements' shares
    are equal); the sums below add the one element's spring and rate N times in
    GmsFriction's order, so the force is the same to the bit."""

    def __init__(self, p: FrictionParams) -> None:
        super().__init__()
        self._curve(p)
        self.sigma2 = p.sigma2
        g = p.gms
        alphas = g.alphas()
        if any(a != alphas[0] for a in alphas):
            raise ValueError(f"the elements' shares differ: {alphas}")
        self.n = g.elements
        self.alpha = alphas[0]
        self.k = g.stiffness
        self.sigma1 = g.damping
        self.c = g.attraction
        self.implicit_damping = self.n * g.damping + p.sigma2
        self.z = 0.0  # every element's
        self.slipping = False
        self.direction = 0.0

    def reset(self, velocity: float) -> None:
        s = _sign(velocity)
        self.z = s * self.alpha * self.g(velocity) / self.k
        self.slipping = s != 0.0
        self.direction = s

    def load(self, z: float) -> None:
        """Every element stuck at z."""
        self.z, self.slipping = z, False

    def step(self, v: float, h: float, stop_force: float, injection: float = 0.0) -> float:
        g = self.g(v)
        s = _sign(v)
        k, c, alpha = self.k, self.c, self.alpha
        z0 = self.z
        limit = alpha * g / k
        if self.slipping and self.direction * v <= 0.0:
            self.slipping = False
        if self.slipping:
            z1 = relax(z0, s * c + injection, c * k / (alpha * g), h)
        else:
            z1 = z0 + (v + injection) * h
            if z1 * s >= limit:
                z1 = s * limit
                self.slipping = True
                self.direction = s
        self.z = z1
        spring = 0.0
        rate = 0.0
        for _ in range(self.n):
            spring += z1
            rate += z1 - z0
        return k * spring + self.sigma1 * rate / h + self.sigma2 * v


class DriftingFriction(FrictionModel):
    """A model whose friction levels drift as a rig warms up: the factor on Fc and Fs goes
    from 1 to 1 + share as 1 − exp(−t/τ), t counted from the start of the run in the model's
    own steps (the simulated rig's `sim.friction.drift_share`, `drift_time_s`)."""

    def __init__(self, inner: FrictionModel, share: float, time_constant_s: float) -> None:
        super().__init__()
        self.inner = inner
        self.share, self.time_constant_s = share, time_constant_s
        self.implicit_damping = inner.implicit_damping
        self.t = 0.0

    def reset(self, velocity: float) -> None:
        self.inner.reset(velocity)

    def step(self, v: float, h: float, stop_force: float, injection: float = 0.0) -> float:
        self.t += h
        self.inner.level = 1.0 + self.share * (1.0 - math.exp(-self.t / self.time_constant_s))
        return self.inner.step(v, h, stop_force, injection)


def make_friction(cfg: FrictionConfig) -> FrictionModel:
    model: FrictionModel
    if cfg.kind == "none":
        return NoFriction()
    if cfg.kind == "stribeck":
        model = StaticFriction(cfg)
    elif cfg.kind == "lugre":
        model = LuGreFriction(cfg)
    else:
        model = GmsFriction(cfg)
    if cfg.drift_share != 0.0:
        return DriftingFriction(model, cfg.drift_share, cfg.drift_time_s)
    return model
