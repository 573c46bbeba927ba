"""`rtctl export`: a run's CAN frames in the formats vendor tools read, written by python-can's
own writers (the file's suffix picks one: .asc, .blf, .log, .csv, .trc, ...)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import can

from rtctl.telemetry import topics
from rtctl.telemetry.mcap_columns import json_objects, read_topic_bytes
from rtctl.telemetry.mcap_format import read_metadata


def export_can(mcap: Path, out: Path) -> Counter[int]:
    """Write the run's /can frames to `out`; how many of each id were written."""
    parts = read_topic_bytes(mcap, [topics.CAN])[topics.CAN]
    frames = json_objects(parts, braces_in_strings=False)
    counts: Counter[int] = Counter(f["id"] for f in frames)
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
    return counts


def describe_counts(mcap: Path, counts: Counter[int]) -> str:
    """The frames written, by id, named as the run's protocol names them (its metadata)."""
    from rtctl.offline.analyze import recorded_frame_names

    names = recorded_frame_names(read_metadata(mcap).get("rtctl", {}))
    return ", ".join(
        f"0x{fid:03X} {names.get(fid, '(not the protocol' + chr(39) + 's)')} {n}"
        for fid, n in sorted(counts.items())
    )
