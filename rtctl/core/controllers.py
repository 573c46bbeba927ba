"""PI velocity control with an output limit and conditional-integration anti-windup.

u_pi = kp·e + x, u = clamp(u_pi + feedforward, ±limit), and x advances by ki·e·dt except when
the output is saturated and the error would push it further in (then x holds). The state `x`
is the caller's to inspect, save or set (bumpless re-activation sets it from the measured
state).
"""

from __future__ import annotations


class PIController:
    def __init__(self, kp: float, ki: float, limit: float) -> None:
        self.kp = kp
        self.ki = ki
        self.limit = limit
        self.integral = 0.0
        self.u_pi = 0.0  # the PI's own part of the last command
        self.saturated = False

    def reset(self, integral: float = 0.0) -> None:
        self.integral = integral
        self.u_pi = 0.0
        self.saturated = False

    def step(self, error: float, dt: float, feedforward: float = 0.0) -> float:
        """The total command for this sample; the integrator advances for the next one."""
        u_pi = self.kp * error + self.integral
        u = u_pi + feedforward
        limit = self.limit
        if u > limit:
            u, self.saturated = limit, True
            winding = error > 0.0
        elif u < -limit:
            u, self.saturated = -limit, True
            winding = error < 0.0
        else:
            self.saturated = False
            winding = False
        if not winding:
            self.integral += self.ki * error * dt
        self.u_pi = u_pi
        return u
