"""What a simulated drive measures of its plant, whatever protocol it speaks: the encoder's
count at the load and the drive's own velocity, sampled at each SYNC.

The count is the plant's position latched `latency_s` before the SYNC (interpolated between
the previous SYNC and this one), through the wiring's sign, rounded to whole counts. The
drive's velocity is the true one (`ideal`, an idealisation), the counts differenced over the
sample interval (`difference`), or a critically damped tracking loop on the counts
(`tracking`), as drives run.
"""

from __future__ import annotations

import math

from rtctl.core.estimators import PllEstimator


class SimEncoder:
    def __init__(
        self,
        counts_per_rev: int,
        velocity_mode: str,
        tracking_bandwidth_hz: float,
        latency_s: float,
        period_s: float,
        encoder_sign: int,
    ) -> None:
        self.counts_per_rad = counts_per_rev / (2.0 * math.pi)
        self.latency_s = latency_s
        self.encoder_sign = encoder_sign
        self._ideal = velocity_mode == "ideal"
        self._tracker = (
            PllEstimator(1.0 / self.counts_per_rad, 2.0 * math.pi * tracking_bandwidth_hz, period_s)
            if velocity_mode == "tracking"
            else None
        )
        self._tracking = False
        self._last_counts = 0
        # The state at the previous SYNC, to sample `latency_s` back by interpolation.
        self._previous = (0.0, 0.0, 0.0)  # t, position, velocity

    def sample(self, t: float, dt: float, position: float, velocity: float) -> tuple[int, float]:
        """(counts, the drive's velocity) for the SYNC at `t`, `dt` after the last one."""
        position, true_velocity = self._latched(t, position, velocity)
        if self.encoder_sign < 0:
            position, true_velocity = -position, -true_velocity
        counts = round(position * self.counts_per_rad)
        if self._ideal or dt <= 0.0:
            reported = true_velocity
        elif self._tracker is not None:
            if not self._tracking:
                self._tracker.reset(counts, true_velocity)
                self._tracking = True
            reported = self._tracker.update(counts, dt, 0.0, 0.0)
        else:
            reported = (counts - self._last_counts) / self.counts_per_rad / dt
        self._last_counts = counts
        return counts, reported

    def _latched(self, t: float, position: float, velocity: float) -> tuple[float, float]:
        """Position and velocity as latched `latency_s` before `t`: interpolated between the
        previous SYNC and this one (a latency beyond one interval holds the previous state)."""
        latency = self.latency_s
        previous = self._previous
        self._previous = (t, position, velocity)
        if latency <= 0.0 or t <= previous[0]:
            return position, velocity
        share = max(0.0, 1.0 - latency / (t - previous[0]))
        return (
            previous[1] + share * (position - previous[1]),
            previous[2] + share * (velocity - previous[2]),
        )
