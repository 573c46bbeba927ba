"""The settings of the physics: friction (LuGre, GMS, the static curve they share) and the
plant; the paper's values by default. The observer's model and the simulated rig's truth are
both of these kinds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rtctl.config.schema import setting
from rtctl.errors import ConfigError

FrictionKind = Literal["none", "stribeck", "lugre", "gms"]


@dataclass(frozen=True)
class GmsParams:
    """Generalised Maxwell-slip elements: N equal elements unless `fractions` says otherwise."""

    elements: int = setting(4, ge=1, le=64)
    stiffness: float = setting(25.0, gt=0.0, unit="N·m/rad")  # k_i of every element
    damping: float = setting(0.0015, ge=0.0, unit="N·m·s/rad")  # σ1i of every element
    attraction: float = setting(0.025, gt=0.0, unit="rad/s")  # C
    fractions: tuple[float, ...] | None = None  # α_i; default 1/N each

    def alphas(self) -> tuple[float, ...]:
        if self.fractions is None:
            return (1.0 / self.elements,) * self.elements
        return self.fractions

    def validate(self, path: str) -> None:
        if self.fractions is None:
            return
        key = f"{path}.fractions"
        if len(self.fractions) != self.elements:
            raise ConfigError(
                key, f"{self.elements} fractions (one per element)", len(self.fractions)
            )
        if any(a <= 0.0 for a in self.fractions) or abs(sum(self.fractions) - 1.0) > 1e-9:
            raise ConfigError(key, "positive fractions summing to 1", list(self.fractions))


@dataclass(frozen=True)
class FrictionParams:
    """The parameters LuGre, GMS and the static model share (the paper's values by default)."""

    fs: float = setting(0.33, gt=0.0, unit="N·m")  # static (breakaway) friction
    fc: float = setting(0.28, ge=0.0, unit="N·m")  # Coulomb friction
    vs: float = setting(0.01, gt=0.0, unit="rad/s")  # Stribeck velocity
    sigma0: float = setting(1000.0, gt=0.0, unit="N·m/rad")  # LuGre bristle stiffness
    sigma1: float = setting(20.0, ge=0.0, unit="N·m·s/rad")  # LuGre bristle damping
    sigma2: float = setting(0.0176, ge=0.0, unit="N·m·s/rad")  # viscous friction
    gms: GmsParams = setting(GmsParams())
    # A contact that differs by direction: Fs and Fc for v < 0 (None: the same as fs, fc).
    fs_negative: float | None = setting(None, gt=0.0, unit="N·m")
    fc_negative: float | None = setting(None, ge=0.0, unit="N·m")
    # δ in exp(−|v/vs|^δ): 2 is the paper's Gaussian Stribeck curve; real contacts run ~0.5–2.
    stribeck_exponent: float = setting(2.0, gt=0.0, le=10.0)

    def validate(self, path: str) -> None:
        def key(name: str) -> str:
            return f"{path}.{name}" if path else name

        if self.fc > self.fs:
            raise ConfigError(key("fc"), f"at most fs = {self.fs:g}", self.fc)
        fs_negative = self.fs if self.fs_negative is None else self.fs_negative
        fc_negative = self.fc if self.fc_negative is None else self.fc_negative
        if fc_negative > fs_negative:
            name = "fc_negative" if self.fc_negative is not None else "fc"
            raise ConfigError(key(name), f"at most fs_negative = {fs_negative:g}", fc_negative)


@dataclass(frozen=True)
class FrictionConfig(FrictionParams):
    kind: FrictionKind = "lugre"
    # A rig's friction drifts as it warms up: the levels (Fc, Fs, both ways) end up
    # 1 + drift_share times the configured, approached as 1 − exp(−t/drift_time_s) from the
    # run's start (the simulated rig's; 0: no drift).
    drift_share: float = setting(0.0, gt=-1.0, le=1.0)
    drift_time_s: float = setting(600.0, gt=0.0, unit="s")


@dataclass(frozen=True)
class Srv02Params:
    """The paper's Table I test-bed."""

    km: float = setting(0.00767, gt=0.0, unit="N·m/A")
    kb: float = setting(0.00767, gt=0.0, unit="V·s/rad")
    gear: float = setting(70.0, gt=0.0)
    j_load: float = setting(2.6583e-5, gt=0.0, unit="kg·m²")
    j_motor: float = setting(3.87e-7, ge=0.0, unit="kg·m²")
    ra: float = setting(2.6, gt=0.0, unit="Ω")
    # What the amplifier controls: the armature voltage (the command in volts; back-EMF damps
    # the motor), or its current, as a CiA 402 drive in cyclic synchronous torque does (the
    # command a torque at the load, N·m; the current loop cancels the back-EMF).
    amplifier: Literal["voltage", "current"] = "voltage"


@dataclass(frozen=True)
class PlantConfig:
    kind: Literal["paper", "srv02"] = "paper"
    inertia: float = setting(0.63, gt=0.0, unit="kg·m²")  # J of the `paper` plant
    srv02: Srv02Params = setting(Srv02Params())
