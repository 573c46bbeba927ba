"""Timing percentiles of a run without keeping every sample: a fixed histogram of 1 µs bins
up to 20 ms (larger values land in the last bin, and the exact maximum is kept). Built once;
recording a sample is an index and an increment."""

from __future__ import annotations

from typing import Final

BINS: Final = 20000  # µs


class LatencyHistogram:
    def __init__(self) -> None:
        self.counts = [0] * (BINS + 1)
        self.n = 0
        self.max = 0.0

    def add(self, microseconds: float) -> None:
        i = int(microseconds)
        if i < 0:
            i = 0
        elif i > BINS:
            i = BINS
        self.counts[i] += 1
        self.n += 1
        if microseconds > self.max:
            self.max = microseconds

    def percentile(self, q: float) -> float:
        """The upper edge of the bin that holds the q-th percentile (q in 0..100), in µs."""
        if self.n == 0:
            return float("nan")
        rank = q / 100.0 * self.n
        seen = 0
        for i, count in enumerate(self.counts):
            seen += count
            if seen >= rank and count:
                return min(float(i + 1), self.max) if i < BINS else self.max
        return self.max

    def at_least(self, microseconds: int) -> int:
        """Samples of `microseconds` or more (whole µs: bins are 1 µs wide)."""
        return sum(self.counts[min(microseconds, BINS) :])

    def summary(self) -> str:
        return (
            f"p50 {self.percentile(50):.0f} / p99 {self.percentile(99):.0f} / "
            f"p99.9 {self.percentile(99.9):.0f} / max {self.max:.0f} µs"
        )
