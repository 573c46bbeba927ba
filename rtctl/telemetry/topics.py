"""What a run records: the row layouts the loop and the rig push, and the MCAP topics and JSON
schemas the recorder turns them into. One definition, so producer and consumer agree."""

from __future__ import annotations

from typing import Any

import orjson

from rtctl.telemetry.ring import RecordLayout

# Fields of the MCAP messages the loop's cycle row becomes.
CONTROL_FIELDS = (
    "t",
    "cycle",
    "reference",
    "velocity",
    "error",
    "u",
    "u_pi",
    "u_comp",
    "position",
    "status",
)
TIMING_FIELDS = (
    "t",
    "cycle",
    "wake_latency_us",
    "sync_to_feedback_us",
    "compute_us",
    "command_sent_us",
    "overrun",
)
# Row layouts in the shared-memory rings. The cycle row is both messages, "t" and "cycle" once.
CYCLE_FIELDS = CONTROL_FIELDS + TIMING_FIELDS[2:]
PLANT_FIELDS = ("t", "velocity", "friction", "command", "position")
CAN_FIELDS = ("t", "id", "dlc", "rx", "data")

CYCLE_LAYOUT = RecordLayout.floats(len(CYCLE_FIELDS))
PLANT_LAYOUT = RecordLayout.floats(len(PLANT_FIELDS))
# A frame as it came: no conversion on the loop's side beyond the struct packing.
CAN_LAYOUT = RecordLayout(
    "<dIBB2x8s",
    [("t", "<f8"), ("id", "<u4"), ("dlc", "u1"), ("rx", "u1"), ("pad", "V2"), ("data", "S8")],
)

CONTROL = "/control"
TIMING = "/timing"
PLANT = "/sim/plant"
CAN = "/can"
EVENTS = "/events"

_NUMBER = {"type": "number"}
_INT = {"type": "integer"}

_DESCRIPTIONS = {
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
        if name in _DESCRIPTIONS:
            prop.setdefault("description", _DESCRIPTIONS[name])
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": list(props),
    }
    return orjson.dumps(schema)


def _numbers(fields: tuple[str, ...], ints: tuple[str, ...] = ()) -> dict[str, Any]:
    return {f: dict(_INT if f in ints else _NUMBER) for f in fields}


SCHEMAS: dict[str, tuple[str, bytes]] = {
    CONTROL: (
        "rtctl.Control",
        _object("rtctl.Control", _numbers(CONTROL_FIELDS, ("cycle", "status"))),
    ),
    TIMING: (
        "rtctl.Timing",
        _object(
            "rtctl.Timing",
            {**_numbers(TIMING_FIELDS[:-1], ("cycle",)), "overrun": {"type": "boolean"}},
        ),
    ),
    PLANT: ("rtctl.SimPlant", _object("rtctl.SimPlant", _numbers(PLANT_FIELDS))),
    CAN: (
        "rtctl.CanFrame",
        _object(
            "rtctl.CanFrame",
            {
                "t": dict(_NUMBER),
                "id": dict(_INT),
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
}
