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


# -- fast column reads for analysis ---------------------------------------------------------------
#
# mcap's Python reader builds an object per record (~4 µs each); a 500 s run at 1 kHz holds
# 3.5 million records, so analysis would take a quarter of a minute. This scanner walks the
# chunks itself, decompresses each once, and slices out only the messages of the topics asked
# for; their JSON is then parsed in one call per topic. It reads the MCAP format's record
# framing only (opcode, length, and the fields of Channel, Chunk and Message records), and
# stops quietly at a truncated tail, like the stream reader above.

_MAGIC = b"\x89MCAP0\r\n"
_OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x04, 0x05, 0x06


def _scan(
    buf: bytes | memoryview, wanted: set[str], channels: dict[int, str], out: dict[str, list[bytes]]
) -> None:
    """Records in `buf` (a file body or a chunk's records): collect wanted messages."""
    import struct

    import zstandard

    unpack_from = struct.unpack_from
    pos, end = 0, len(buf)
    while pos + 9 <= end:
        op = buf[pos]
        (length,) = unpack_from("<Q", buf, pos + 1)
        body = pos + 9
        nxt = body + length
        if nxt > end:
            return  # truncated
        if op == _OP_MESSAGE:
            (cid,) = unpack_from("<H", buf, body)
            topic = channels.get(cid)
            if topic in wanted:
                out[topic].append(bytes(buf[body + 22 : nxt]))
        elif op == _OP_CHANNEL:
            cid, _schema, tlen = unpack_from("<HHI", buf, body)
            channels[cid] = bytes(buf[body + 8 : body + 8 + tlen]).decode()
        elif op == _OP_CHUNK:
            (usize,) = unpack_from("<Q", buf, body + 16)
            (clen,) = unpack_from("<I", buf, body + 28)
            compression = bytes(buf[body + 32 : body + 32 + clen])
            rpos = body + 32 + clen
            (rlen,) = unpack_from("<Q", buf, rpos)
            records = buf[rpos + 8 : rpos + 8 + rlen]
            if compression == b"zstd":
                records = zstandard.ZstdDecompressor().decompress(records, max_output_size=usize)
            elif compression:
                raise ValueError(f"unsupported chunk compression {compression!r}")
            _scan(records, wanted, channels, out)
        pos = nxt


def read_payloads(path: str | Path, topics: Iterable[str]) -> dict[str, list[bytes]]:
    """The raw JSON payloads of each topic, in file order."""
    wanted = set(topics)
    out: dict[str, list[bytes]] = {t: [] for t in wanted}
    data = Path(path).read_bytes()
    if not data.startswith(_MAGIC):
        raise ValueError(f"{path} is not an MCAP file")
    _scan(memoryview(data)[len(_MAGIC) :], wanted, {}, out)
    return out


def decode_rows(payloads: list[bytes]) -> list[dict[str, Any]]:
    """Parse many JSON objects in one call."""
    if not payloads:
        return []
    rows: list[dict[str, Any]] = orjson.loads(b"[" + b",".join(payloads) + b"]")
    return rows


def columns(rows: list[dict[str, Any]], fields: Iterable[str]) -> dict[str, Any]:
    """Numeric fields of decoded rows as numpy arrays (booleans as 0/1)."""
    import numpy as np

    n = len(rows)
    return {f: np.fromiter((r[f] for r in rows), dtype=float, count=n) for f in fields}
