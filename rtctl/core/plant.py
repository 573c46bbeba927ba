"""Rigid-body plants with friction: J·ω̇ = b·u − B·ω − F(ω, state), with the parameters of
rtctl.core.plant_model (armature inductance neglected as in the paper's eq. 1). The simulated
rig runs it; identification simulates it to fit a friction model to what a rig did.

Each sub-step treats the linear damping (back-EMF plus the friction model's stiff bristle
damping) implicitly and the rest explicitly, so the step stays stable for the srv02's 17 ms
time constant and for LuGre's σ1 at any sub-step the user picks.
"""

from __future__ import annotations

from rtctl.core.plant_model import PlantParameters
from rtctl.friction.models import FrictionModel


class Plant:
    def __init__(self, params: PlantParameters, friction: FrictionModel) -> None:
        self.params = params
        self.friction = friction
        self.position = 0.0
        self.velocity = 0.0
        self.friction_force = 0.0  # over the last sub-step

    def reset(self, velocity: float = 0.0, position: float = 0.0) -> None:
        self.position = position
        self.velocity = velocity
        self.friction.reset(velocity)
        self.friction_force = 0.0

    def advance(self, command: float, duration: float, substeps: int) -> None:
        """Hold `command` for `duration` seconds, integrated in `substeps` equal steps."""
        if duration <= 0.0:
            return
        h = duration / substeps
        j = self.params.inertia
        torque = self.params.input_gain * command
        b = self.params.damping
        model = self.friction
        c = model.implicit_damping
        w = self.velocity
        x = self.position
        f = self.friction_force
        for _ in range(substeps):
            # The friction that would stop the load exactly at the end of this sub-step.
            stop = torque + (j / h + c) * w
            f = model.step(w, h, stop)
            w_next = (j * w + h * (torque - f + c * w)) / (j + h * (c + b))
            x += 0.5 * h * (w + w_next)
            w = w_next
        self.velocity = w
        self.position = x
        self.friction_force = f

    def positions(
        self, commands: list[float], period: float, substeps: int, cycles: int, stop_at: float
    ) -> list[float]:
        """The position at each of `cycles` cycles' starts, from now, each cycle holding the
        next of `commands` (the last held beyond them), up to the first past `stop_at`. An
        offline fit (rtctl.offline.identify_breakaway) runs this thousands of times a ramp:
        a loop the hot path compiles, not one interpreted cycle by cycle around advance."""
        out = [self.position]
        last = len(commands) - 1
        k = 1
        while k < cycles:
            self.advance(commands[min(k - 1, last)], period, substeps)
            out.append(self.position)
            k += 1
            if self.position > stop_at:  # the rest cannot matter
                break
        return out
