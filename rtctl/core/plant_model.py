"""The rigid-body model of the servo, J·ω̇ = b·u − B·ω − F, from a plant config: what the
simulated plant integrates and what a model-based velocity estimator assumes.

`paper`: the paper's normalised servo (u a torque, b = 1, B = 0). `srv02`: the Table I DC servo
seen at the load (u the armature voltage, b = A·Km/Ra, B = A²·Km·Kb/Ra, J = J_l + A²·J_m); on a
current-controlled amplifier (`srv02.amplifier: current`, a CiA 402 drive in CST) u is the
torque at the load and the current loop leaves no back-EMF damping (b = 1, B = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

from rtctl.config import PlantConfig


@dataclass(frozen=True)
class PlantParameters:
    inertia: float  # J, kg·m² at the load
    input_gain: float  # b: torque per unit command
    damping: float  # B: linear damping not counted as friction (back-EMF)


def plant_parameters(cfg: PlantConfig) -> PlantParameters:
    if cfg.kind == "paper":
        return PlantParameters(cfg.inertia, 1.0, 0.0)
    p = cfg.srv02
    inertia = p.j_load + p.gear**2 * p.j_motor
    if p.amplifier == "current":
        return PlantParameters(inertia=inertia, input_gain=1.0, damping=0.0)
    return PlantParameters(
        inertia=inertia,
        input_gain=p.gear * p.km / p.ra,
        damping=p.gear**2 * p.km * p.kb / p.ra,
    )
