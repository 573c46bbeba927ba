"""What the controller watches each cycle, and the slew limit it applies to its command.

`Supervisor.check` returns the reason for a safe stop, or None. The loop then commands zero, the
backend disables the amplifier, and the reason is logged and shown. The amplifier's own
lifecycle is watched by rtctl.core.amplifier. A limit that merely acts (slew) returns a changed
command, and the loop reports it as an event at a limited rate.
"""

from __future__ import annotations

from rtctl.config import SafetyConfig
from rtctl.core.hal import DriveWarning, Measurement, Status


class Supervisor:
    """Owns the `safety` section, its live changes included (`apply`): the limits it checks and
    the slew limit it holds the command to."""

    def __init__(self, cfg: SafetyConfig, rad_per_count: float, period_s: float = 1e-3) -> None:
        self.cfg = cfg
        self.rad_per_count = rad_per_count
        self.slew = SlewLimiter(cfg.slew_limit, period_s)
        self._period = period_s
        self.lost_in_row = 0
        self._last_position: float | None = None
        self._still_cycles = 0
        # Net travel the reported velocity claims while the count stood: signed, since a load
        # oscillating within one count (presliding under a small sine) travels nowhere.
        self._still_travel = 0.0

    def apply(self, cfg: SafetyConfig, velocity: float) -> None:
        """A planned change of the section (limits only tighten online: rtctl.config.changes),
        from this cycle on."""
        self.cfg = cfg
        self.slew.step = cfg.slew_limit * self._period

    def check(self, t: float, status: Status, m: Measurement) -> str | None:
        cfg = self.cfg
        if status != Status.OK:
            self.lost_in_row += 1
            if self.lost_in_row > cfg.max_lost_feedback:
                return (
                    f"no valid feedback for {self.lost_in_row} cycles "
                    f"(limit {cfg.max_lost_feedback})"
                )
        else:
            self.lost_in_row = 0
        if t - m.heartbeat_t > cfg.heartbeat_timeout_s:
            return (
                f"servo heartbeat lost: none for {t - m.heartbeat_t:.3f} s "
                f"(limit {cfg.heartbeat_timeout_s:g} s)"
            )
        if status != Status.OK:
            return None
        if m.warnings:
            if cfg.stop_on_following_error and m.warnings & DriveWarning.FOLLOWING_ERROR:
                return "the drive reports a following error"
            if cfg.stop_on_internal_limit and m.warnings & DriveWarning.INTERNAL_LIMIT:
                return "the drive reports its internal limit active (safety.stop_on_internal_limit)"
        velocity = m.velocity
        if abs(velocity) > cfg.max_velocity:
            return f"velocity {velocity:.4g} rad/s beyond the limit {cfg.max_velocity:g}"
        window = cfg.position_window
        if window is not None and not window[0] <= m.position <= window[1]:
            return (
                f"position {m.position:.4g} rad outside the window [{window[0]:g}, {window[1]:g}]"
            )
        return self._check_encoder(m)

    def _check_encoder(self, m: Measurement) -> str | None:
        """Position and velocity must agree over the interval between the two samples compared
        (the drive's, so a stall or lost frames between them are no jump)."""
        last = self._last_position
        self._last_position = m.position
        if last is None:
            return None
        step = m.position - last
        interval = m.sample_interval_s
        unexplained = abs(step - m.velocity * interval)
        if unexplained > self.cfg.max_position_step:
            return (
                f"encoder jump: position moved {step:.4g} rad in {interval * 1e3:.4g} ms, "
                f"{unexplained:.4g} rad more than the velocity explains"
            )
        if step == 0.0:
            self._still_cycles += 1
            self._still_travel += m.velocity * interval
            if (
                self._still_cycles >= self.cfg.frozen_encoder_cycles
                and abs(self._still_travel) > 8 * self.rad_per_count
            ):
                return (
                    f"encoder frozen: no count change in {self._still_cycles} cycles "
                    f"while the velocity says {m.velocity:.4g} rad/s"
                )
        else:
            self._still_cycles = 0
            self._still_travel = 0.0
        return None


class SlewLimiter:
    """The command may change by at most `rate` per second (0: free). `limit` returns the
    command it lets through; one that differs from what was asked is the limit acting."""

    def __init__(self, rate: float, period_s: float) -> None:
        self.step = rate * period_s
        self.last = 0.0

    def reset(self, command: float = 0.0) -> None:
        self.last = command

    def limit(self, command: float) -> float:
        step = self.step
        if step > 0.0:
            last = self.last
            if command > last + step:
                command = last + step
            elif command < last - step:
                command = last - step
        self.last = command
        return command
