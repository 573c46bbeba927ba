"""Faults the simulated rig injects, decided per cycle and reproducible from a seed.

Each random fault draws from its own stream, so turning one on does not change when another
strikes. Counts of what was injected are kept, so a test can compare what happened with what
the controller saw.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from rtctl.config import FaultsConfig


@dataclass
class InjectedCounts:
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    corrupted: int = 0
    error_frames: int = 0
    frozen_cycles: int = 0
    jumps: int = 0
    amplifier_faults: int = 0
    silent_cycles: int = 0


class FaultInjector:
    def __init__(self, cfg: FaultsConfig) -> None:
        self.cfg = cfg
        self.counts = InjectedCounts()
        self._streams = [random.Random(cfg.seed * 16 + i) for i in range(5)]
        self._jumped = False
        self._faulted = False
        self._frozen: tuple[int, float] | None = None
        self.any_random = any(
            (
                cfg.drop_feedback,
                cfg.delay_feedback,
                cfg.duplicate_feedback,
                cfg.corrupt_feedback,
                cfg.error_frames,
            )
        )

        # Timed faults (silence, amplifier fault, encoder jump or freeze): the device asks
        # about them each cycle only when one is configured.
        self.any_timed = any(
            at is not None
            for at in (
                cfg.silent_at_s,
                cfg.amplifier_fault_at_s,
                cfg.encoder_jump_at_s,
                cfg.freeze_encoder_at_s,
            )
        )

    def _chance(self, stream: int, p: float) -> bool:
        return p > 0.0 and self._streams[stream].random() < p

    def silent(self, t: float) -> bool:
        at, lasting = self.cfg.silent_at_s, self.cfg.silent_for_s
        if at is not None and t >= at and (lasting is None or t < at + lasting):
            self.counts.silent_cycles += 1
            return True
        return False

    def amplifier_fault(self, t: float) -> bool:
        """True once, the first cycle at or after the configured time."""
        at = self.cfg.amplifier_fault_at_s
        if at is not None and not self._faulted and t >= at:
            self._faulted = True
            self.counts.amplifier_faults += 1
            return True
        return False

    def encoder(self, t: float, counts: int, velocity: float) -> tuple[int, float]:
        """The encoder reading as reported (a jump's offset added, or frozen)."""
        cfg = self.cfg
        offset = 0
        if cfg.encoder_jump_at_s is not None and t >= cfg.encoder_jump_at_s:
            offset = cfg.encoder_jump_counts
            if not self._jumped:
                self._jumped = True
                self.counts.jumps += 1
        if cfg.freeze_encoder_at_s is not None and t >= cfg.freeze_encoder_at_s:
            if self._frozen is None:
                self._frozen = (counts + offset, velocity)
            self.counts.frozen_cycles += 1
            return self._frozen
        return counts + offset, velocity

    def drop(self) -> bool:
        if self._chance(0, self.cfg.drop_feedback):
            self.counts.dropped += 1
            return True
        return False

    def delay(self) -> bool:
        if self._chance(1, self.cfg.delay_feedback):
            self.counts.delayed += 1
            return True
        return False

    def duplicate(self) -> bool:
        if self._chance(2, self.cfg.duplicate_feedback):
            self.counts.duplicated += 1
            return True
        return False

    def corrupt(self, data: bytes) -> bytes:
        if not self._chance(3, self.cfg.corrupt_feedback):
            return data
        self.counts.corrupted += 1
        bit = self._streams[3].randrange(8 * len(data))
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        return bytes(flipped)

    def error_frame(self) -> bool:
        if self._chance(4, self.cfg.error_frames):
            self.counts.error_frames += 1
            return True
        return False
