"""Model-based friction observers: a copy of the friction model driven by the measured
velocity, with a correction term −k·(ω − v_ref) added to every bristle rate (Canudas de Wit et
al. 1995, with velocity-error injection: with the PI loop the map from the velocity error to
the estimation error is passive, where injecting the integrated error, as the 1995 paper does
with a PID, destabilises this loop for J above about 0.08).

The copy is stepped exactly as the plant's model would be over the coming hold interval (ω held
for one period), so with k = 0 and an exact model the estimate is the friction the plant will
see, to the accuracy of ω being held.
"""

from __future__ import annotations

import math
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


PAPER_GAIN = 0.25  # k when the config names none and the velocity is not estimated slowly
INJECTION_MARGIN = 1.5


def injection_budget(inertia: float, estimate_bandwidth: float) -> float:
    """J·(ω_e / INJECTION_MARGIN)²: the injection gain times the contact's stiffness that a
    velocity estimate of bandwidth ω_e (rad/s) supports. In presliding the injection closes a
    loop through the estimate: a wrong bristle state z̃ is a force σ0·z̃ on the inertia, its
    velocity comes back as k·ω into dz̃/dt, so z̃'' = −(k·σ0/J)·z̃, a loop of natural frequency
    √(k·σ0/J). Fed an estimate slower than that, it rings: at 4 096 counts (the model
    estimator at 2 Hz) the paper's k = 0.25 puts it at 3.2 Hz, and the loop's true mse is 6×
    ideal sensing's, against 2.3× at k = 0.05. Kept at or below ω_e / 1.5."""
    return inertia * (estimate_bandwidth / INJECTION_MARGIN) ** 2


def contact_stiffness(cfg: ObserverConfig) -> float:
    """The observer model's presliding stiffness: σ0 (LuGre), the elements' sum (GMS)."""
    if cfg.kind == "gms":
        return cfg.model.gms.stiffness * cfg.model.gms.elements
    return cfg.model.sigma0


def injection_gain(cfg: ObserverConfig, budget: float = math.inf) -> float:
    """The observer's k: the config's if it names one; else PAPER_GAIN, lowered to what the
    velocity estimate supports (`budget` from `injection_budget`; inf for the drive's
    velocity or ideal sensing)."""
    if cfg.gain is not None:
        return cfg.gain
    return min(PAPER_GAIN, budget / contact_stiffness(cfg))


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


def make_observer(cfg: ObserverConfig, budget: float = math.inf) -> FrictionObserver:
    if cfg.kind == "none":
        return NoObserver()
    model: FrictionModel = (
        LuGreFriction(cfg.model) if cfg.kind == "lugre" else GmsFriction(cfg.model)
    )
    return ModelObserver(model, injection_gain(cfg, budget))


class Compensation:
    """The loop's friction compensation, and the owner of the `observer` section's live
    changes: a new kind or model builds a new observer, started where the plant is (the
    velocity the loop hands over, as at activation); a new gain retunes the one running. The
    velocity estimate's injection budget holds for every observer built here.

    `config` None: an observer built elsewhere (a test's), which any change replaces."""

    def __init__(
        self,
        observer: FrictionObserver,
        config: ObserverConfig | None = None,
        budget: float = math.inf,
    ) -> None:
        self.observer = observer
        self.config = config
        self.budget = budget

    @classmethod
    def of(cls, config: ObserverConfig, budget: float = math.inf) -> Compensation:
        return cls(make_observer(config, budget), config, budget)

    def apply(self, config: ObserverConfig, velocity: float) -> None:
        old = self.config
        if old is None or config.kind != old.kind or config.model != old.model:
            observer = make_observer(config, self.budget)
            observer.reset(velocity)
            self.observer = observer
        elif config.gain != old.gain and isinstance(self.observer, ModelObserver):
            self.observer.gain = injection_gain(config, self.budget)
        self.config = config
