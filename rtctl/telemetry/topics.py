"""What a run records: the row layouts the loop and the rig push, and the MCAP topics and JSON
schemas the recorder turns them into. One definition, so producer and consumer agree."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import orjson

from rtctl.telemetry.fixed_proto import FixedMessage
from rtctl.telemetry.ring import RecordLayout

CONTROL = "/control"
TIMING = "/timing"
PLANT = "/sim/plant"
CAN = "/can"
EVENTS = "/events"
PARAMS = "/params"  # every change of a setting while running: live (rtctl tune) or scheduled

# Every payload is one JSON object and a newline. A JSON reader ignores the newline, and a
# chunk's payloads gathered side by side are newline-delimited JSON as they lie, which Arrow
# parses without a pass to split them (files from before end without it: readers accept both).
_NEWLINE = orjson.OPT_APPEND_NEWLINE


def payload(message: dict[str, Any]) -> bytes:
    """A message's MCAP payload: its JSON and a newline."""
    return orjson.dumps(message, option=_NEWLINE)


def can_payload(t: float, frame_id: int, data: bytes, rx: bool) -> bytes:
    """A /can payload. The id and the length come first, so a reader can count frames by id
    and length from each payload's first bytes (`{"id":291,"dlc":8,...`) without parsing the
    two million frames of a long run."""
    return orjson.dumps(
        {"id": frame_id, "dlc": len(data), "data": data.hex(), "t": t, "dir": "rx" if rx else "tx"},
        option=_NEWLINE,
    )


CAN_HEAD = b'{"id":'


@dataclass(frozen=True)
class RecordField:
    """One value of a ring row: its name, how it is written to JSON, and the topics it
    appears in."""

    name: str
    kind: type[float] | type[int] | type[bool] = float
    topics: tuple[str, ...] = (CONTROL,)


BOTH = (CONTROL, TIMING)
# The loop's cycle record: the one list that the loop's packer, the recorder's JSON encoders
# and every reader take their order from.
CYCLE_RECORD = (
    RecordField("t", float, BOTH),
    RecordField("cycle", int, BOTH),
    RecordField("reference"),
    RecordField("velocity"),
    RecordField("error"),
    RecordField("u"),
    RecordField("u_pi"),
    RecordField("u_comp"),
    RecordField("position"),
    RecordField("status", int),
    RecordField("wake_latency_us", float, (TIMING,)),
    RecordField("sync_to_feedback_us", float, (TIMING,)),
    RecordField("compute_us", float, (TIMING,)),
    RecordField("command_sent_us", float, (TIMING,)),
    RecordField("overrun", bool, (TIMING,)),
)
PLANT_RECORD = (
    RecordField("t", float, (PLANT,)),
    RecordField("velocity", float, (PLANT,)),
    RecordField("friction", float, (PLANT,)),
    RecordField("command", float, (PLANT,)),
    RecordField("position", float, (PLANT,)),
)


def fields_of(record: tuple[RecordField, ...], topic: str) -> tuple[str, ...]:
    return tuple(f.name for f in record if topic in f.topics)


CYCLE_FIELDS = tuple(f.name for f in CYCLE_RECORD)


def _message(full_name: str, record: tuple[RecordField, ...], topic: str) -> FixedMessage:
    return FixedMessage(full_name, tuple((f.name, f.kind) for f in record if topic in f.topics))


# The cycle topics as protobuf messages of one fixed layout (see fixed_proto): most of a run's
# messages and bytes, read back as arrays without parsing. The other topics stay JSON.
MESSAGES: dict[str, FixedMessage] = {
    CONTROL: _message("rtctl.Control", CYCLE_RECORD, CONTROL),
    TIMING: _message("rtctl.Timing", CYCLE_RECORD, TIMING),
    PLANT: _message("rtctl.SimPlant", PLANT_RECORD, PLANT),
}
CONTROL_FIELDS = fields_of(CYCLE_RECORD, CONTROL)
TIMING_FIELDS = fields_of(CYCLE_RECORD, TIMING)
PLANT_FIELDS = tuple(f.name for f in PLANT_RECORD)


def keyword_packer(
    record: tuple[RecordField, ...], push: Callable[..., object]
) -> Callable[..., object]:
    """`pack(*, name=value, ...)`: calls push(values...) in the record's order. Generated
    with the names as keyword-only parameters, so a caller cannot put a value in the wrong
    place, and a keyword call costs what a positional one does."""
    names = ", ".join(f.name for f in record)
    source = f"def pack(*, {names}):\n    return push({names})\n"
    namespace: dict[str, Any] = {"push": push}
    exec(compile(source, "<rtctl.telemetry.topics packer>", "exec"), namespace)
    packer: Callable[..., object] = namespace["pack"]
    return packer


def block_encoder(record: tuple[RecordField, ...], topic: str) -> Callable[[Any], bytes]:
    """`encode(block)`: a ring block's rows (floats in the record's order, one row a message)
    as `MESSAGES[topic]` messages back to back; message i is bytes [i * size, (i + 1) * size).
    A block at a time, as numpy arrays: no Python step per message."""
    message = MESSAGES[topic]
    index = [i for i, f in enumerate(record) if topic in f.topics]

    def encode(block: Any) -> bytes:
        return message.encode_rows([block[:, i] for i in index])  # cast to each field's kind

    return encode


CYCLE_LAYOUT = RecordLayout.floats(len(CYCLE_FIELDS))
PLANT_LAYOUT = RecordLayout.floats(len(PLANT_FIELDS))
# A frame as it came: no conversion on the loop's side beyond the struct packing.
CAN_LAYOUT = RecordLayout(
    "<dIBB2x8s",
    [("t", "<f8"), ("id", "<u4"), ("dlc", "u1"), ("rx", "u1"), ("pad", "V2"), ("data", "S8")],
)

_NUMBER = {"type": "number"}
_INT = {"type": "integer"}
_ANY: dict[str, Any] = {"type": ["number", "string", "boolean", "array", "object", "null"]}

# What each field means: in the JSON schemas, and as the cycle topics' channel metadata.
DESCRIPTIONS = {
    "t": "seconds since the start of the run, on the loop's clock",
    "reference": "reference velocity, rad/s",
    "velocity": "velocity, rad/s",
    "error": "reference − measured velocity, rad/s",
    "u": "command sent (N·m or V)",
    "u_pi": "PI part of the command",
    "u_comp": "friction compensation (observer estimate), 0 without an observer",
    "position": "position at the load, rad",
    "status": "driver status of the cycle's read: 0 ok, 1 no feedback, 2 inactive, 3 bus error",
    "friction": "true friction force",
    "command": "command the amplifier applied",
    "wake_latency_us": "how late the loop woke after its deadline, µs",
    "sync_to_feedback_us": "SYNC sent to matching feedback received, µs",
    "compute_us": "feedback received to command sent, µs",
    "command_sent_us": "deadline to command sent, µs",
}


def _object(title: str, props: dict[str, Any]) -> bytes:
    for name, prop in props.items():
        if name in DESCRIPTIONS:
            prop.setdefault("description", DESCRIPTIONS[name])
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": list(props),
    }
    return orjson.dumps(schema)


# The JSON topics' schemas (the cycle topics' are in MESSAGES).
SCHEMAS: dict[str, tuple[str, bytes]] = {
    CAN: (
        "rtctl.CanFrame",
        _object(
            "rtctl.CanFrame",
            {
                "t": dict(_NUMBER),
                "id": dict(_INT),
                "dlc": {"type": "integer", "description": "payload length, bytes"},
                "data": {"type": "string", "description": "payload, hex"},
                "dir": {"type": "string", "enum": ["rx", "tx"]},
            },
        ),
    ),
    EVENTS: (
        "rtctl.Event",
        _object(
            "rtctl.Event",
            {
                "t": dict(_NUMBER),
                "level": {"type": "string", "enum": ["info", "warning", "error"]},
                "kind": {"type": "string"},
                "message": {"type": "string"},
            },
        ),
    ),
    PARAMS: (
        "rtctl.ParamChange",
        _object(
            "rtctl.ParamChange",
            {
                "t": dict(_NUMBER),
                "cycle": {"type": "integer", "description": "the cycle it took effect at"},
                "key": {"type": "string", "description": "dotted config key"},
                "old": {**_ANY, "description": "the value before"},
                "new": {**_ANY, "description": "the value from this cycle on"},
                "source": {"type": "string", "enum": ["tune", "schedule"]},
                "received_t": {
                    "type": ["number", "null"],
                    "description": "when the control socket received it, loop clock; "
                    "null for a scheduled change",
                },
            },
        ),
    ),
}
