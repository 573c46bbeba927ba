"""What a run's loop counted, and the evaluator beside it that scores the tracking.

The loop counts its own cycles, overruns and losses; how well the velocity followed the
reference is the evaluator's: from the cycle the amplifier is enabled, against the measured
velocity always and against the plant's true velocity where the backend knows it (simulation).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from rtctl.core.regimes import NEAR_ZERO_RAD_S
from rtctl.core.timing import LatencyHistogram


@dataclass
class LoopStats:
    cycles: int = 0
    overruns: int = 0
    skipped: int = 0
    lost_feedback: int = 0
    failed_writes: int = 0  # commands the bus refused
    saturated_cycles: int = 0  # the command clamped to the output limit
    # Tracking counts from the cycle the amplifier is enabled: before it nothing is controlled.
    enabled_cycles: int = 0
    sum_sq_error: float = 0.0  # against the measured velocity
    max_abs_error: float = 0.0
    # Against the plant's true velocity, where the backend knows it (simulation); else nan.
    sum_sq_true_error: float = math.nan
    max_abs_true_error: float = math.nan
    # The same, over the enabled cycles whose |reference| < NEAR_ZERO_RAD_S.
    near_zero_cycles: int = 0
    sum_sq_near_zero_error: float = 0.0
    sum_sq_near_zero_true_error: float = math.nan
    stop_reason: str = ""
    safe_stop: bool = False  # the run ended because a safety check tripped
    interrupted: bool = False  # the run ended because it was asked to (a signal)
    wake_latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    compute: LatencyHistogram = field(default_factory=LatencyHistogram)
    sync_to_feedback: LatencyHistogram = field(default_factory=LatencyHistogram)

    @property
    def mse(self) -> float:
        return self.sum_sq_error / self.enabled_cycles if self.enabled_cycles else math.nan

    @property
    def true_mse(self) -> float:
        n = self.enabled_cycles
        return self.sum_sq_true_error / n if n else math.nan

    @property
    def near_zero_mse(self) -> float:
        n = self.near_zero_cycles
        return self.sum_sq_near_zero_error / n if n else math.nan

    @property
    def near_zero_true_mse(self) -> float:
        n = self.near_zero_cycles
        return self.sum_sq_near_zero_true_error / n if n else math.nan


class TrackingEvaluator:
    """Scores each controlled cycle into `stats`: the error against the measured velocity and,
    given the plant's true velocity (`true_velocity`), against the truth, overall and near
    zero velocity (|reference| < NEAR_ZERO_RAD_S)."""

    def __init__(self, stats: LoopStats, true_velocity: Callable[[], float] | None) -> None:
        self.stats = stats
        self.true_velocity = true_velocity
        if true_velocity is not None:
            stats.sum_sq_true_error = stats.max_abs_true_error = 0.0
            stats.sum_sq_near_zero_true_error = 0.0

    def add(self, reference: float, error: float) -> None:
        stats = self.stats
        stats.enabled_cycles += 1
        stats.sum_sq_error += error * error
        if abs(error) > stats.max_abs_error:
            stats.max_abs_error = abs(error)
        near_zero = -NEAR_ZERO_RAD_S < reference < NEAR_ZERO_RAD_S
        if near_zero:
            stats.near_zero_cycles += 1
            stats.sum_sq_near_zero_error += error * error
        if self.true_velocity is not None:
            true_error = reference - self.true_velocity()
            stats.sum_sq_true_error += true_error * true_error
            if abs(true_error) > stats.max_abs_true_error:
                stats.max_abs_true_error = abs(true_error)
            if near_zero:
                stats.sum_sq_near_zero_true_error += true_error * true_error
