"""The shared-memory ring: order, wrap-around, drops when full, and a second process."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest

from rtctl.telemetry import topics
from rtctl.telemetry.ring import RecordLayout, RingSpec, ShmRing


def test_rows_come_out_in_order_across_the_wrap() -> None:
    ring = ShmRing.create(RecordLayout.floats(3), 8)
    try:
        out = []
        for i in range(30):
            assert ring.push(float(i), 2.0 * i, -1.0)
            if i % 5 == 4:
                out.append(ring.take())
        rows = np.concatenate(out)
        assert rows[:, 0].tolist() == [float(i) for i in range(30)]
        assert rows[:, 1].tolist() == [2.0 * i for i in range(30)]
        assert ring.dropped == 0 and ring.pending() == 0
    finally:
        ring.close()


def test_a_full_ring_drops_and_counts_but_keeps_what_it_has() -> None:
    ring = ShmRing.create(RecordLayout.floats(1), 4)
    try:
        results = [ring.push(float(i)) for i in range(6)]
        assert results == [True] * 4 + [False] * 2
        assert ring.dropped == 2
        assert ring.take()[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0]
        assert ring.push(9.0)
        assert ring.take(limit=10)[:, 0].tolist() == [9.0]
    finally:
        ring.close()


def test_can_records_keep_their_bytes() -> None:
    ring = ShmRing.create(topics.CAN_LAYOUT, 4)
    try:
        ring.push(0.5, 0x181, 3, 1, b"\x01\x00\x00")
        (row,) = ring.take().tolist()
        t, fid, dlc, rx, _pad, data = row
        assert (t, fid, dlc, rx) == (0.5, 0x181, 3, 1)
        assert data.ljust(dlc, b"\0")[:dlc] == b"\x01\x00\x00"
    finally:
        ring.close()


def test_mismatched_layout_is_refused() -> None:
    with pytest.raises(ValueError, match="differ in size"):
        RecordLayout("<3d", ("<f8", (2,)))


def _consume(spec: RingSpec, expected: int, queue: mp.Queue) -> None:  # type: ignore[type-arg]
    ring = ShmRing.attach(spec)
    got: list[float] = []
    while len(got) < expected:
        got.extend(ring.take()[:, 0].tolist())
    ring.close()
    queue.put(got)


def test_another_process_reads_what_this_one_writes() -> None:
    ctx = mp.get_context("spawn")
    ring = ShmRing.create(RecordLayout.floats(2), 64)
    queue = ctx.Queue()
    child = ctx.Process(target=_consume, args=(ring.spec, 5000, queue))
    child.start()
    try:
        sent = 0
        while sent < 5000:
            if ring.push(float(sent), 0.0):
                sent += 1
        assert queue.get(timeout=60) == [float(i) for i in range(5000)]
    finally:
        child.join(timeout=10)
        ring.close()
