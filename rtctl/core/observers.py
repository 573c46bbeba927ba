"""Model-based friction observers: a copy of the friction model driven by the measured
velocity, with a correction term −k·(ω − v_ref) added to every bristle rate (Canudas de Wit et
al. 1995, with velocity-error injection; see the paper notes for why not the integrated error).

The copy is stepped exactly as the plant's model would be over the coming hold interval (ω held
for one period), so with k = 0 and an exact model the estimate is the friction the plant will
see, to the accuracy of ω being held.
"""

from __future__ import annotations

from typing import Protocol

from rtctl.config import ObserverConfig
from rtctl.friction.models import FrictionModel, GmsFriction, LuGreFriction


class FrictionObserver(Protocol):
    estimate: float

    def reset(self, velocity: float) -> None: ...

    def step(self, velocity: float, reference: float, dt: float) -> float: ...


class NoObserver:
    estimate = 0.0

    def reset(self, velocity: float) -> None:
        pass

    def step(self, velocity: float, reference: float, dt: float) -> float:
        return 0.0


class ModelObserver:
    def __init__(self, model: FrictionModel, gain: float) -> None:
        self.model = model
        self.gain = gain
        self.estimate = 0.0

    def reset(self, velocity: float) -> None:
        self.model.reset(velocity)
        self.estimate = 0.0

    def step(self, velocity: float, reference: float, dt: float) -> float:
        self.estimate = self.model.step(velocity, dt, 0.0, -self.gain * (velocity - reference))
        return self.estimate


def make_observer(cfg: ObserverConfig) -> FrictionObserver:
    if cfg.kind == "none":
        return NoObserver()
    model: FrictionModel = (
        LuGreFriction(cfg.model) if cfg.kind == "lugre" else GmsFriction(cfg.model)
    )
    return ModelObserver(model, cfg.gain)
