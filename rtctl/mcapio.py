"""Reading rtctl's MCAP files back: messages by topic and the run's metadata.

Reads in file order with mcap's stream reader, so a file that was never finalised (a run that
was killed) gives everything up to its last complete chunk.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import orjson
import yaml


def iter_records(
    path: str | Path, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_time_ns, payload) for each message, in file order."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    wanted = set(topics) if topics is not None else None
    channels: dict[int, str] = {}
    with open(path, "rb") as stream:
        reader = StreamReader(stream, skip_magic=False, emit_chunks=False)
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id, "")
                    if wanted is None or topic in wanted:
                        yield topic, record.log_time, record.data
        except (McapError, EOFError, ValueError):
            return  # a truncated tail: keep what was read


def read_topic(path: str | Path, topic: str) -> list[dict[str, Any]]:
    return [orjson.loads(data) for _, _, data in iter_records(path, [topic])]


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as stream:
        for record in StreamReader(stream, emit_chunks=False).records:
            if isinstance(record, Metadata):
                out[record.name] = dict(record.metadata)
    return out


def read_config(path: str | Path) -> dict[str, Any]:
    """The effective config a run recorded, as a plain mapping."""
    text = read_metadata(path)["rtctl"]["config"]
    data: dict[str, Any] = yaml.safe_load(text)
    return data
