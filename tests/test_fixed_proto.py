"""The cycle topics' protobuf layout: round trips, the bytes protobuf's own runtime writes and
reads (what Foxglove and `mcap cat` decode them with), and payloads that are not the layout."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtctl.telemetry import topics
from rtctl.telemetry.fixed_proto import FixedMessage, LayoutError

TIMING = FixedMessage("rtctl.Probe", (("t", float), ("cycle", int), ("x", float), ("late", bool)))

rows = st.lists(
    st.tuples(
        st.floats(allow_nan=False),
        st.integers(-(2**63), 2**63 - 1),
        st.floats(allow_nan=True),
        st.booleans(),
    ),
    min_size=1,
    max_size=30,
)


def _columns(values: list[tuple[float, int, float, bool]]) -> list[list[object]]:
    return [list(column) for column in zip(*values, strict=True)]


@given(rows)
def test_messages_round_trip(values: list[tuple[float, int, float, bool]]) -> None:
    data = TIMING.encode_rows(_columns(values))
    assert len(data) == len(values) * TIMING.size == len(values) * (4 + 8 + 8 + 8 + 1)
    decoded = TIMING.dicts(data)
    for (t, cycle, x, late), message in zip(values, decoded, strict=True):
        assert message["t"] == t and message["cycle"] == cycle and message["late"] is late
        assert message["x"] == x or (math.isnan(x) and math.isnan(message["x"]))
        assert type(message["cycle"]) is int
    columns = TIMING.columns(data, ("cycle", "late"))
    assert columns["late"].tolist() == [float(v[3]) for v in values]


@given(rows)
def test_protobufs_runtime_writes_the_same_bytes_and_reads_ours(
    values: list[tuple[float, int, float, bool]],
) -> None:
    descriptor_pb2 = pytest.importorskip("google.protobuf.descriptor_pb2")
    from google.protobuf import descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(TIMING.descriptor_set()).file:
        pool.Add(file)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("rtctl.Probe"))
    ours = TIMING.encode_rows(_columns(values))
    for i, (t, cycle, x, late) in enumerate(values):
        theirs = cls(t=t, cycle=cycle, x=x, late=late)
        one = ours[i * TIMING.size : (i + 1) * TIMING.size]
        if not math.isnan(x):  # NaN payload bits may differ; the value is NaN either way
            assert theirs.SerializeToString() == one
        parsed = cls.FromString(one)
        assert (parsed.t, parsed.cycle, parsed.late) == (t, cycle, late)


def test_every_cycle_topic_reads_back_from_its_own_descriptor() -> None:
    for topic, message in topics.MESSAGES.items():
        again = FixedMessage.from_descriptor_set(message.descriptor_set(), message.full_name)
        assert again == message, topic
        assert [name for name, _ in message.fields] == list(
            topics.fields_of(
                topics.PLANT_RECORD if topic == topics.PLANT else topics.CYCLE_RECORD, topic
            )
        )


def test_payloads_not_of_the_layout_are_refused() -> None:
    data = TIMING.encode_rows([[1.0], [2], [3.0], [False]])
    with pytest.raises(LayoutError, match="whole"):
        TIMING.view(data[:-1])
    shifted = bytearray(data)
    shifted[9] ^= 0xFF  # the second field's tag
    with pytest.raises(LayoutError, match="tag"):
        TIMING.view(bytes(shifted))
    with pytest.raises(LayoutError, match="no field"):
        TIMING.columns(data, ("nope",))
    other = FixedMessage("rtctl.Other", (("a", float),))
    with pytest.raises(LayoutError, match=r"no message rtctl\.Probe"):
        FixedMessage.from_descriptor_set(other.descriptor_set(), "rtctl.Probe")
    assert np.frombuffer(data, dtype=TIMING.dtype).size == 1
