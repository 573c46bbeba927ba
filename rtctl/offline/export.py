"""`rtctl export`: a run's CAN frames in the formats vendor tools read, written by python-can's
own writers (the file's suffix picks one: .asc, .blf, .log, .csv, .trc, ...)."""

from __future__ import annotations

from pathlib import Path

import can

from rtctl.telemetry import topics
from rtctl.telemetry.mcap_columns import json_objects, read_topic_bytes


def export_can(mcap: Path, out: Path) -> int:
    parts = read_topic_bytes(mcap, [topics.CAN])[topics.CAN]
    frames = json_objects(parts, braces_in_strings=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    with can.Logger(str(out)) as writer:
        for f in frames:
            writer.on_message_received(
                can.Message(
                    timestamp=f["t"],
                    arbitration_id=f["id"],
                    is_extended_id=False,
                    data=bytes.fromhex(f["data"]),
                    is_rx=f["dir"] == "rx",
                    channel=0,
                )
            )
    return len(frames)
