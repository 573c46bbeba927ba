"""Reading rtctl's MCAP files: the format's records, the run's metadata, and each topic's
payloads by the file's own indexes.

`iter_messages` reads in file order with mcap's stream reader (the reference), so a file that
was never finalised (a run that was killed) gives everything up to its last complete chunk;
`topic_chunks` reads the same by the MessageIndex records, a chunk at a time, for analysis.
Turning payloads into columns and rows is rtctl.telemetry.mcap_columns'.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import orjson
import yaml

from rtctl.telemetry.fixed_proto import FixedMessage


def iter_messages(
    path: str | Path, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, bytes, FixedMessage | None]]:
    """(topic, log_time_ns, payload, its fixed protobuf layout or None for JSON) for each
    message, in file order, through mcap's own stream reader (the reference the fast reader
    below is tested against)."""
    import struct

    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    wanted = set(topics) if topics is not None else None
    channels: dict[int, tuple[str, FixedMessage | None]] = {}
    schemas: dict[int, Schema] = {}
    with open(path, "rb") as stream:
        reader = StreamReader(stream, skip_magic=False, emit_chunks=False)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    schema = schemas.get(record.schema_id)
                    layout = None
                    if record.message_encoding == "protobuf" and schema is not None:
                        layout = FixedMessage.from_descriptor_set(schema.data, schema.name)
                    channels[record.id] = (record.topic, layout)
                elif isinstance(record, Message):
                    topic, layout = channels.get(record.channel_id, ("", None))
                    if wanted is None or topic in wanted:
                        yield topic, record.log_time, record.data, layout
        except (McapError, EOFError, ValueError, struct.error):
            return  # a truncated tail (mcap's reader meets it as any of these): keep what was read


def iter_records(
    path: str | Path, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, the message decoded) for each message, in file order."""
    for topic, log_time, data, layout in iter_messages(path, topics):
        yield topic, log_time, decode_message(data, layout)


def decode_message(data: bytes, layout: FixedMessage | None) -> dict[str, Any]:
    """One payload as a mapping: JSON, or the fixed protobuf layout."""
    if layout is not None:
        return layout.dicts(data)[0]
    message: dict[str, Any] = orjson.loads(data)
    return message


def read_topic(path: str | Path, topic: str) -> list[dict[str, Any]]:
    return [message for _, _, message in iter_records(path, [topic])]


def mapped(path: str | Path) -> memoryview:
    """The file's bytes, mapped rather than read: a long run's file is not copied."""
    import mmap

    with open(path, "rb") as f:
        if not f.seek(0, 2):
            return memoryview(b"")  # an empty file cannot be mapped
        return memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Metadata records by name. They sit between chunks, so only the top-level record framing
    is walked (mcap's readers would parse every message index on the way)."""
    import struct

    data = mapped(path)
    out: dict[str, dict[str, str]] = {}
    pos, end = 8, len(data)

    def string(at: int) -> tuple[str, int]:
        (n,) = struct.unpack_from("<I", data, at)
        return bytes(data[at + 4 : at + 4 + n]).decode(), at + 4 + n

    while pos + 9 <= end:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + length > end:
            break  # truncated
        if op == _OP_METADATA:
            name, at = string(pos + 9)
            (map_bytes,) = struct.unpack_from("<I", data, at)
            at += 4
            stop = at + map_bytes
            entries: dict[str, str] = {}
            while at < stop:
                key, at = string(at)
                entries[key], at = string(at)
            out[name] = entries
        pos += 9 + length
    return out


def read_config(path: str | Path) -> dict[str, Any]:
    """The effective config a run recorded, as a plain mapping."""
    text = read_metadata(path)["rtctl"]["config"]
    data: dict[str, Any] = yaml.safe_load(text)
    return data


# -- fast column reads for analysis ---------------------------------------------------------------
#
# mcap's Python reader builds an object per record (~4 µs each); a 500 s run at 1 kHz holds
# 3.5 million records, so analysis through it would take a quarter of a minute. This reader
# uses the MCAP format's own indexes instead: after each chunk the writer puts a MessageIndex
# per channel listing the offset of every message of that channel in the chunk. The chunk is
# decompressed once and the payloads of the wanted channels are gathered with numpy by those
# offsets, with no Python step per message; the cycle topics' fixed protobuf layout is then
# viewed as arrays, and JSON (older files, other topics) parsed by Arrow (see
# `numeric_columns`). It reads only the record framing and the fields of Schema, Channel,
# Chunk, MessageIndex and Footer records, and stops quietly at a truncated tail, keeping every
# complete chunk.

_MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX = 0x03, 0x04, 0x05, 0x06, 0x07
_OP_METADATA = 0x0C
_OP_FOOTER = 0x02
_MESSAGE_HEADER = 22  # channel id u16, sequence u32, log time u64, publish time u64


class _Catalog:
    """The file's channels (id → topic) and, for channels whose messages are of the fixed
    protobuf layout (the cycle topics), that layout from the channel's schema."""

    def __init__(self) -> None:
        self.channels: dict[int, str] = {}
        self.layouts: dict[str, FixedMessage] = {}
        self._schemas: dict[int, tuple[str, str, bytes]] = {}

    def scan(self, records: memoryview, until: int | None = None) -> None:
        """Collect the Schema and Channel records among `records` (a chunk's, or the summary
        section's), stopping once channel `until` is known. A writer may put a channel's
        record anywhere before its first message: at the head of the first chunk, or in the
        chunk where the channel is first used; it is found early there, so the scan is
        short."""
        import struct

        def string(at: int) -> tuple[bytes, int]:
            (n,) = struct.unpack_from("<I", records, at)
            return bytes(records[at + 4 : at + 4 + n]), at + 4 + n

        pos = 0
        while pos + 9 <= len(records):
            op = records[pos]
            (length,) = struct.unpack_from("<Q", records, pos + 1)
            if op == _OP_SCHEMA:
                (sid,) = struct.unpack_from("<H", records, pos + 9)
                name, at = string(pos + 11)
                encoding, at = string(at)
                data, _ = string(at)
                self._schemas[sid] = (name.decode(), encoding.decode(), data)
            elif op == _OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", records, pos + 9)
                topic, at = string(pos + 13)
                encoding, _ = string(at)
                self.channels[cid] = topic.decode()
                schema = self._schemas.get(sid)
                if encoding == b"protobuf" and schema is not None and schema[1] == "protobuf":
                    self.layouts[topic.decode()] = FixedMessage.from_descriptor_set(
                        schema[2], schema[0]
                    )
                if cid == until:
                    return
            pos += 9 + length


def _summary_channels(data: memoryview, catalog: _Catalog) -> None:
    """The schemas and channels listed in a finished file's summary section; nothing for a
    file cut short (no footer)."""
    import struct

    footer = len(data) - 8 - 29  # Footer record (opcode, length, 20 bytes), then magic
    if footer < 8 or bytes(data[-8:]) != _MAGIC or data[footer] != _OP_FOOTER:
        return
    (summary_start,) = struct.unpack_from("<Q", data, footer + 9)
    if 8 <= summary_start < footer:
        catalog.scan(data[summary_start:footer])


class TopicParts(list[bytes]):
    """A topic's payloads chunk by chunk, and the fixed protobuf layout they are in (None:
    JSON, one object and a newline each)."""

    def __init__(self, message: FixedMessage | None = None) -> None:
        super().__init__()
        self.message = message


def _gather(records: Any, offsets: Any) -> bytes:
    """The payloads of the message records at `offsets` (sorted), concatenated.

    The payloads are declared to Arrow as every other value of one binary array over the
    chunk (payload, the next record's header, payload, ...) and Arrow's `take` copies the
    payload values out in C++: no Python object per message. (A join of memoryview slices
    made 3.5 million objects for a 500 s run, 1 s of its analysis; an index array of every
    payload byte moved nine bytes for each one.)"""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc

    if offsets.size == 0:
        return b""
    length_bytes = records[offsets[:, None] + 1 + np.arange(8)]
    lengths = length_bytes.copy().view("<u8").ravel().astype(np.int64) - _MESSAGE_HEADER
    starts = offsets.astype(np.int64) + (9 + _MESSAGE_HEADER)
    bounds = np.empty(2 * starts.size, dtype=np.int64)
    bounds[0::2] = starts
    bounds[1::2] = starts + lengths
    spans = pa.LargeBinaryArray.from_buffers(
        pa.large_binary(), bounds.size - 1, [None, pa.py_buffer(bounds), pa.py_buffer(records)]
    )
    payloads = pc.take(
        spans,
        pa.array(np.arange(0, bounds.size, 2, dtype=np.int64)),
        memory_pool=pa.system_memory_pool(),  # as in `numeric_columns`
    )
    _, value_offsets, data = payloads.buffers()
    end = int(np.frombuffer(value_offsets, dtype=np.int64)[-1])
    return bytes(memoryview(data)[:end])


def _heads(records: Any, offsets: Any, width: int) -> bytes:
    """The first `width` bytes from each payload at `offsets`, side by side (past a payload
    shorter than that: whatever follows it in the chunk, or zeros at its end)."""
    import numpy as np

    if offsets.size == 0:
        return b""
    padded = np.concatenate([records, np.zeros(width, dtype=np.uint8)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, width)
    # one row copied per message: no index per byte
    heads: bytes = windows[offsets.astype(np.int64) + (9 + _MESSAGE_HEADER)].tobytes()
    return heads


def _chunk_layout(data: memoryview) -> Iterator[tuple[int, list[int]]]:
    """(a Chunk record's body offset, the body offsets of the MessageIndex records after it)
    for each complete chunk, from the top-level record framing alone."""
    import struct

    chunk: tuple[int, list[int]] | None = None
    pos, end = 8, len(data)
    while pos + 9 <= end:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        body, nxt = pos + 9, pos + 9 + length
        if nxt > end:
            break  # truncated: keep what came before
        if op == _OP_CHUNK:
            if chunk is not None:
                yield chunk
            chunk = (body, [])
        elif op == _OP_MESSAGE_INDEX and chunk is not None:
            chunk[1].append(body)
        pos = nxt
    if chunk is not None:
        yield chunk


def _chunk_records(data: memoryview, body: int) -> bytes | memoryview:
    """A chunk's records, decompressed."""
    import struct

    import zstandard

    (usize,) = struct.unpack_from("<Q", data, body + 16)
    (clen,) = struct.unpack_from("<I", data, body + 28)
    compression = bytes(data[body + 32 : body + 32 + clen])
    rpos = body + 32 + clen
    (rlen,) = struct.unpack_from("<Q", data, rpos)
    raw = data[rpos + 8 : rpos + 8 + rlen]
    if compression == b"zstd":
        out: bytes = zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
        return out
    if compression:
        raise ValueError(f"unsupported chunk compression {compression!r}")
    return raw


def topic_chunks(
    path: str | Path,
    wanted: set[str],
    t_from: float | None,
    t_to: float | None,
    widths: dict[str, int],
) -> Iterator[tuple[str, FixedMessage | None, bytes]]:
    """(topic, its fixed protobuf layout or None for JSON, that topic's payloads in one chunk,
    concatenated) in file order; for a topic in
    `widths`, each payload's first `widths[topic]` bytes instead. The next chunk is
    decompressed on another thread while this one's payloads are gathered and parsed (zstd
    lets go of the interpreter while it works)."""
    import struct
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    data = mapped(path)
    if bytes(data[:8]) != _MAGIC:
        raise ValueError(f"{path} is not an MCAP file")
    catalog = _Catalog()
    _summary_channels(data, catalog)
    channels = catalog.channels
    base: int | None = None
    lo = -1 if t_from is None else round(t_from * 1e9)
    hi = (1 << 64) - 1 if t_to is None else round(t_to * 1e9)
    chunks = _chunk_layout(data)
    with ThreadPoolExecutor(max_workers=1) as pool:
        ahead: deque[tuple[int, list[int], Future[bytes | memoryview]]] = deque()

        def prefetch() -> None:
            for body, indexes in chunks:
                ahead.append((body, indexes, pool.submit(_chunk_records, data, body)))
                return

        prefetch()
        prefetch()
        while ahead:
            body, indexes, pending = ahead.popleft()
            prefetch()
            records: Any = np.frombuffer(pending.result(), dtype=np.uint8)
            if base is None:
                (base,) = struct.unpack_from("<Q", data, body)  # its first message's time
            for index in indexes:
                (cid,) = struct.unpack_from("<H", data, index)
                if cid not in channels:
                    catalog.scan(memoryview(records), until=cid)
                topic = channels.get(cid)
                if topic not in wanted:
                    continue
                (nbytes,) = struct.unpack_from("<I", data, index + 2)
                entries = np.frombuffer(data[index + 6 : index + 6 + nbytes], dtype="<u8")
                since_start = entries[0::2].astype(np.int64) - np.int64(base)
                keep = (since_start >= lo) & (since_start <= hi)
                offsets = np.sort(entries[1::2][keep].astype(np.int64))
                layout = catalog.layouts.get(topic)
                if topic in widths:
                    yield topic, layout, _heads(records, offsets, widths[topic])
                else:
                    yield topic, layout, _gather(records, offsets)
