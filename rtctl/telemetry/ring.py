"""A single-producer, single-consumer ring of fixed-size records in shared memory.

The producer pushes a record with one `struct.pack_into` and a counter store: no lock, no
allocation beyond the argument tuple, never a wait. When the ring is full the record is dropped
and counted; the consumer (the recorder process) reads whole blocks as numpy arrays.

Layout: a header of uint64 counters (written, read, dropped), each on its own 64-byte cache
line, then capacity records. The producer writes the record before it publishes the new write
count, and the consumer copies records out before it publishes the new read count; aligned
8-byte stores are atomic on the platforms this runs on, so neither side ever sees a
half-published counter.

The producer keeps its own copy of the write count and of the last read count it saw, and
reads the consumer's count only when its copy says the ring is full: every read of a line the
other core has just written is a cache miss, and the counters once shared one line, so each
push and each take bounced it between the cores.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from multiprocessing import shared_memory
from typing import Any

import numpy as np

HEADER_BYTES = 192
WRITTEN, READ, DROPPED = 0, 8, 16  # uint64 indexes: one 64-byte line each


@dataclass(frozen=True)
class RecordLayout:
    """A record as `struct` packs it and as numpy reads it; the two must have one size."""

    fmt: str
    dtype: Any  # anything np.dtype() accepts

    def __post_init__(self) -> None:
        if struct.calcsize(self.fmt) != np.dtype(self.dtype).itemsize:
            raise ValueError(f"struct {self.fmt!r} and dtype {self.dtype!r} differ in size")

    @classmethod
    def floats(cls, width: int) -> RecordLayout:
        return cls(f"<{width}d", ("<f8", (width,)))


@dataclass(frozen=True)
class RingSpec:
    """What a second process needs to attach to a ring."""

    shm_name: str
    layout: RecordLayout
    capacity: int


class ShmRing:
    def __init__(
        self, shm: shared_memory.SharedMemory, layout: RecordLayout, capacity: int, owner: bool
    ) -> None:
        self._shm = shm
        self.layout = layout
        self.capacity = capacity
        self.owner = owner
        buf = shm.buf
        assert buf is not None  # an open segment always has a buffer
        self._buf = buf
        self._header = buf[:HEADER_BYTES].cast("Q")
        self._pack_into = struct.Struct(layout.fmt).pack_into
        self._size = struct.calcsize(layout.fmt)
        self._records = np.ndarray(
            (capacity,), dtype=np.dtype(layout.dtype), buffer=buf, offset=HEADER_BYTES
        )
        # Each side's own copies (see the module's docstring); a ring object is either the
        # producer's or the consumer's.
        self._written = int(self._header[WRITTEN])
        self._read_seen = int(self._header[READ])

    @classmethod
    def create(cls, layout: RecordLayout, capacity: int) -> ShmRing:
        size = HEADER_BYTES + struct.calcsize(layout.fmt) * capacity
        shm = shared_memory.SharedMemory(create=True, size=size)
        assert shm.buf is not None
        shm.buf[:HEADER_BYTES] = bytes(HEADER_BYTES)
        return cls(shm, layout, capacity, owner=True)

    @classmethod
    def attach(cls, spec: RingSpec) -> ShmRing:
        # The creating process owns the segment and unlinks it. Before Python 3.13 (no
        # track=False) attaching registers the name again with the resource tracker, which a
        # spawned child shares with its parent: the registration is the same one, so the
        # parent's unlink settles it.
        try:
            shm = shared_memory.SharedMemory(name=spec.shm_name, track=False)  # type: ignore[call-arg]
        except TypeError:
            shm = shared_memory.SharedMemory(name=spec.shm_name)
        return cls(shm, spec.layout, spec.capacity, owner=False)

    @property
    def spec(self) -> RingSpec:
        return RingSpec(self._shm.name, self.layout, self.capacity)

    # -- producer ----------------------------------------------------------------------------
    def push(self, *values: Any) -> bool:
        written = self._written
        capacity = self.capacity
        if written - self._read_seen >= capacity:
            self._read_seen = self._header[READ]
            if written - self._read_seen >= capacity:
                self._header[DROPPED] += 1  # the producer alone writes it; drops are rare
                return False
        self._pack_into(self._buf, HEADER_BYTES + (written % capacity) * self._size, *values)
        self._written = written = written + 1
        self._header[WRITTEN] = written
        return True

    def free(self) -> int:
        """Records the producer can push before the ring is full."""
        self._read_seen = self._header[READ]
        return self.capacity - (self._written - self._read_seen)

    # -- consumer ----------------------------------------------------------------------------
    def pending(self) -> int:
        return int(self._header[WRITTEN] - self._header[READ])

    def take(self, limit: int | None = None) -> np.ndarray:
        """Copy out up to `limit` waiting records, oldest first, and release them."""
        header = self._header
        read = self._read_seen  # the consumer's own count: it alone writes READ
        count = header[WRITTEN] - read
        if limit is not None:
            count = min(count, limit)
        start = read % self.capacity
        end = start + count
        if end <= self.capacity:
            block = self._records[start:end].copy()
        else:
            block = np.concatenate((self._records[start:], self._records[: end - self.capacity]))
        self._read_seen = read + count
        header[READ] = read + count
        return block

    @property
    def dropped(self) -> int:
        return int(self._header[DROPPED])

    def close(self) -> None:
        # Views into the buffer must go before the segment can close.
        self._header.release()
        del self._records, self._buf, self._pack_into
        self._shm.close()
        if self.owner:
            self._shm.unlink()
