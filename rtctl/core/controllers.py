"""Velocity controllers behind one protocol, and loading the one a config names.

A controller is any class of this shape (the built-in PI is one, not a special case):

    class MyController:
        def __init__(self, params: Mapping[str, Any]) -> None: ...
        def reset(self, velocity: float) -> None: ...        # at activation
        def update(self, reference: float, velocity: float, dt: float) -> float: ...

`update` returns the controller's own command (logged as `u_pi`); the loop adds the friction
observer's compensation (`u_comp`) and then applies the limits. State is the controller's own,
explicit and inspectable; the loop owns time and passes dt.

`controller.kind` is `pi` or `package.module:ClassName`; a user's class gets
`controller.params` as it is. A class that cannot be imported, lacks a method, or raises in
`__init__` is a config error, found before anything moves.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from rtctl.config import ControllerConfig
from rtctl.errors import ConfigError, Described

METHODS = ("reset", "update")


class Controller(Protocol):
    def reset(self, velocity: float) -> None: ...

    def update(self, reference: float, velocity: float, dt: float) -> float: ...


class PIController:
    """PI on the velocity error with conditional-integration anti-windup.

    u_pi = kp·e + x, and x advances by ki·e·dt except when |u_pi| is at the output limit and the
    error would push it further (then x holds). The integrator `x` is the caller's to inspect,
    save or set.
    """

    def __init__(self, params: Mapping[str, Any]) -> None:
        self.kp = float(params["kp"])
        self.ki = float(params["ki"])
        self.limit = float(params["output_limit"])
        self.integral = 0.0
        self.saturated = False
        self.error = 0.0  # the last update's, for a bumpless change of kp

    def reset(self, velocity: float) -> None:
        """Activation starts from the measured state: no integrator carried over."""
        del velocity  # a PI on the error needs nothing of the plant's state
        self.integral = 0.0
        self.saturated = False
        self.error = 0.0

    def update(self, reference: float, velocity: float, dt: float) -> float:
        """This sample's command; the integrator advances for the next one."""
        error = self.error = reference - velocity
        u_pi = self.kp * error + self.integral
        limit = self.limit
        if u_pi > limit:
            self.saturated = True
            winding = error > 0.0
        elif u_pi < -limit:
            self.saturated = True
            winding = error < 0.0
        else:
            self.saturated = False
            winding = False
        if not winding:
            self.integral += self.ki * error * dt
        return u_pi

    def retune(self, kp: float, ki: float, output_limit: float) -> None:
        """New gains, bumpless: the integrator takes up the change of kp·e at the last
        error, so the next command continues from the last one instead of jumping by
        (kp_new − kp_old)·e. A new ki needs nothing: the integrator holds ki·∫e already."""
        self.integral += (self.kp - kp) * self.error
        self.kp, self.ki, self.limit = kp, ki, output_limit

    def apply(self, cfg: ControllerConfig) -> None:
        """Its section's live change: the gains and the limit, bumpless."""
        self.retune(cfg.kp, cfg.ki, cfg.output_limit)


def _user_class(kind: str) -> type[Any]:
    module_name, _, class_name = kind.partition(":")
    wanted = "pi or an importable 'package.module:ClassName'"
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # an ImportError, or whatever the module raises while importing
        found = Described(f"{kind!r} ({type(exc).__name__}: {exc})")
        raise ConfigError("controller.kind", wanted, found) from None
    cls = getattr(module, class_name, None)
    if not isinstance(cls, type):
        raise ConfigError("controller.kind", wanted, Described(f"{kind!r} (no class {class_name})"))
    missing = [m for m in METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise ConfigError(
            "controller.kind",
            "a class with reset(velocity) and update(reference, velocity, dt)",
            Described(f"{kind!r} (no method {', '.join(missing)})"),
        )
    return cls


class ControllerStage:
    """The controller a config names, the limit on the loop's total command, and the owner of
    the `controller` section's live changes: a controller with `apply(section)` (the built-in
    PI) takes the whole section; a user's class with `retune(params)` takes new
    `controller.params` (the schema refuses them for a class without it)."""

    def __init__(self, cfg: ControllerConfig, controller: Controller | None = None) -> None:
        self.controller = controller if controller is not None else make_controller(cfg)
        self.name = cfg.kind
        self.output_limit = cfg.output_limit
        self.config = cfg

    def apply(self, cfg: ControllerConfig, velocity: float) -> None:
        del velocity  # a controller keeps its own state across a change
        apply: Callable[[ControllerConfig], None] | None = getattr(self.controller, "apply", None)
        if apply is not None:
            apply(cfg)
        elif cfg.params != self.config.params:
            retune: Callable[[dict[str, Any]], None] | None = getattr(
                self.controller, "retune", None
            )
            if retune is not None:
                retune(dict(cfg.params))
        self.output_limit = cfg.output_limit
        self.config = cfg


def make_controller(cfg: ControllerConfig) -> Controller:
    """The controller the config names, built: a ConfigError if it cannot be."""
    if cfg.kind == "pi":
        return PIController({"kp": cfg.kp, "ki": cfg.ki, "output_limit": cfg.output_limit})
    cls = _user_class(cfg.kind)
    try:
        controller: Controller = cls(dict(cfg.params))
    except Exception as exc:  # whatever the user's __init__ raises
        raise ConfigError(
            "controller.params",
            f"parameters that {cfg.kind} accepts",
            Described(f"{cfg.params} ({type(exc).__name__}: {exc})"),
        ) from None
    return controller
