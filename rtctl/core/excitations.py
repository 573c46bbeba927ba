"""Open-loop test signals for identification experiments, as controllers of the ordinary
kind (`controller.kind: rtctl.core.excitations:CommandRamp`): they run in the same loop,
through the same driver, supervisor and recorder as any run, and only the command differs.

- `CommandRamp`: from rest, the command ramps at `rate` (units/s) in `direction` after
  `hold_s`, until |velocity| exceeds `stop_velocity`: then zero, and the plant coasts to rest
  (breakaway: the command at which motion starts is the static friction); with `coast_s`,
  the run ends that long after the stop (`finished`), the load at rest again, rather than
  idling out a duration planned for the largest Fs.
- `CommandSine`: `offset + amplitude·sin(2π·f·t)` (small reversals in presliding).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


class CommandRamp:
    def __init__(self, params: Mapping[str, Any]) -> None:
        self.rate = float(params["rate"])
        self.direction = 1.0 if float(params.get("direction", 1.0)) >= 0.0 else -1.0
        self.stop_velocity = float(params["stop_velocity"])
        self.hold_s = float(params.get("hold_s", 0.0))
        coast = params.get("coast_s")
        self.coast_s = math.inf if coast is None else float(coast)
        if self.rate <= 0.0 or self.stop_velocity <= 0.0 or self.coast_s < 0.0:
            raise ValueError("rate and stop_velocity must be > 0, coast_s ≥ 0")
        self.t = 0.0
        self.stopped_at = math.inf  # finite once the load has slid past stop_velocity

    def reset(self, velocity: float) -> None:
        del velocity
        self.t, self.stopped_at = 0.0, math.inf

    def update(self, reference: float, velocity: float, dt: float) -> float:
        del reference
        self.t += dt
        if self.stopped_at < math.inf:
            return 0.0
        if abs(velocity) > self.stop_velocity:
            self.stopped_at = self.t
            return 0.0
        return self.direction * self.rate * max(0.0, self.t - self.hold_s)

    def finished(self) -> bool:
        """Stopped, and coast_s have passed since: the experiment has what it came for."""
        return self.t >= self.stopped_at + self.coast_s


class CommandSine:
    def __init__(self, params: Mapping[str, Any]) -> None:
        self.amplitude = float(params["amplitude"])
        self.frequency = float(params["frequency_hz"])
        self.offset = float(params.get("offset", 0.0))
        self.t = 0.0

    def reset(self, velocity: float) -> None:
        del velocity
        self.t = 0.0

    def update(self, reference: float, velocity: float, dt: float) -> float:
        del reference, velocity
        u = self.offset + self.amplitude * math.sin(2.0 * math.pi * self.frequency * self.t)
        self.t += dt
        return u
