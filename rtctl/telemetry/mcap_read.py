"""Reading rtctl's MCAP files back: messages by topic and the run's metadata.

Reads in file order with mcap's stream reader, so a file that was never finalised (a run that
was killed) gives everything up to its last complete chunk.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Any

import orjson
import yaml

from rtctl.telemetry.fixed_proto import FixedMessage, LayoutError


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


def _mapped(path: str | Path) -> memoryview:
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

    data = _mapped(path)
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


def _topic_chunks(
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

    data = _mapped(path)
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


def read_topic_bytes(
    path: str | Path,
    topics: Iterable[str],
    t_from: float | None = None,
    t_to: float | None = None,
    heads: dict[str, int] | None = None,
) -> dict[str, TopicParts]:
    """Each wanted topic's payloads in file order, concatenated chunk by chunk (JSON as
    `{..}\n{..}\n...`, or messages of the topic's fixed protobuf layout back to back; one
    bytes object per chunk: small pieces keep the later passes over them in the CPU's cache).
    `t_from`/`t_to` keep messages logged in that window, in seconds from the file's first
    message (the run's start). A topic in `heads` gives only each message's first
    `heads[topic]` bytes, side by side: enough to count /can frames by id without copying
    them out whole."""
    return read_columns(path, {}, t_from, t_to, raw=topics, heads=heads)[1]


def read_columns(
    path: str | Path,
    columns: dict[str, tuple[str, ...]],
    t_from: float | None = None,
    t_to: float | None = None,
    raw: Iterable[str] = (),
    heads: dict[str, int] | None = None,
) -> tuple[dict[str, dict[str, Any]], dict[str, TopicParts]]:
    """`numeric_columns` of each topic in `columns` and `read_topic_bytes` of the topics in
    `raw` and `heads`, in one pass over the file. The columns are made as the chunks are
    read, so only the numbers are kept (a 500 s run's analysis peaks at 380 MiB; holding its
    JSON first took 1 GB), and memory never touched before is the slowest thing a process
    can ask a virtual machine for."""
    from concurrent.futures import ThreadPoolExecutor

    widths = heads or {}
    parts: dict[str, TopicParts] = {t: TopicParts() for t in (*raw, *widths)}
    # Batches parsed on their own thread while the next chunks are gathered: a 500 s run's
    # analysis 2.4-3.2 s against 2.8-3.8 s parsed in turn (five rounds each, alternating).
    with ThreadPoolExecutor(max_workers=1) as pool:
        parsers = {topic: _ColumnParser(fields, pool) for topic, fields in columns.items()}
        wanted = set(parsers) | set(parts)
        for topic, layout, part in _topic_chunks(path, wanted, t_from, t_to, widths):
            if topic in parsers:
                parsers[topic].feed(part, layout)
            else:
                parts[topic].message = layout
                parts[topic].append(part)
        return {topic: parser.result() for topic, parser in parsers.items()}, parts


def _delimited(part: bytes) -> bytes:
    """A chunk's payloads as newline-delimited JSON, newline-terminated: as written since
    payloads end in a newline; split at each `}{` for a file from before."""
    return part if part.endswith(b"\n") else part.replace(b"}{", b"}\n{") + b"\n"


class _ColumnParser:
    """Float columns of a topic fed a chunk's payloads at a time: of a fixed protobuf layout,
    viewed at once; JSON objects, parsed by Arrow's C++ JSON reader (pyarrow comes with
    rerun-sdk) whenever a batch of text has gathered. Given an executor, a batch is parsed
    there (Arrow lets go of the interpreter) while the next one is gathered; one batch at a
    time, so the columns keep their order."""

    BATCH_BYTES = 8 << 20  # Arrow parses a batch's 1 MB blocks on every core

    def __init__(self, fields: tuple[str, ...], executor: Executor | None = None) -> None:
        self.fields = fields
        self._executor = executor
        self._inflight: Future[None] | None = None
        self._pending: list[bytes] = []
        self._size = 0
        self._arrays: dict[str, list[Any]] = {name: [] for name in fields}

    def feed(self, part: bytes, layout: FixedMessage | None = None) -> None:
        if not part:
            return
        if layout is not None:  # fixed protobuf layout: viewed, not parsed
            try:
                columns = layout.columns(part, self.fields)
            except LayoutError as exc:
                raise ValueError(f"payloads do not parse as columns {self.fields}: {exc}") from None
            for name in self.fields:
                self._arrays[name].append(columns[name])
            return
        self._pending.append(_delimited(part))
        self._size += len(part)
        if self._size >= self.BATCH_BYTES:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        text = b"".join(self._pending)
        self._pending, self._size = [], 0
        self._wait()
        if self._executor is None:
            self._parse(text)
        else:
            self._inflight = self._executor.submit(self._parse, text)

    def _wait(self) -> None:
        if self._inflight is not None:
            inflight, self._inflight = self._inflight, None
            inflight.result()

    def _parse(self, text: bytes) -> None:
        import io

        import numpy as np
        import pyarrow as pa
        import pyarrow.json as pj

        # Types are inferred: orjson writes every float with a decimal point and every integer
        # without, so a column keeps one type throughout; booleans become 0/1 below.
        try:
            table = pj.read_json(
                io.BytesIO(text),
                read_options=pj.ReadOptions(block_size=1 << 20),
                # The system allocator: Arrow's default (mimalloc) took 2-4x as long to parse
                # a 500 s run's /control (0.8-1.9 s against 0.42 s, side by side, here).
                memory_pool=pa.system_memory_pool(),
            )
            for name in self.fields:
                column = table.column(name).to_numpy(zero_copy_only=False)
                self._arrays[name].append(np.asarray(column, dtype=float))
        except (pa.ArrowInvalid, KeyError) as exc:
            raise ValueError(f"payloads do not parse as columns {self.fields}: {exc}") from None

    def result(self) -> dict[str, Any]:
        import numpy as np

        self._flush()
        self._wait()
        return {
            name: np.concatenate(arrays) if arrays else np.empty(0)
            for name, arrays in self._arrays.items()
        }


def numeric_columns(parts: list[bytes], fields: tuple[str, ...]) -> dict[str, Any]:
    """Columns of a topic's payloads (`read_topic_bytes`) with numeric or boolean values, as
    float arrays: messages of a fixed protobuf layout when the parts say so, else
    concatenated JSON objects (`{..}\n{..}\n`, or `{..}{..}` from older files)."""
    parser = _ColumnParser(fields)
    layout = getattr(parts, "message", None)
    for part in parts:
        parser.feed(part, layout)
    return parser.result()


_PUNCTUATION = bytes.maketrans(b"{},", b"   ")


def decode_rows(payloads: list[bytes]) -> list[dict[str, Any]]:
    """Parse many JSON objects in one call."""
    if not payloads:
        return []
    rows: list[dict[str, Any]] = orjson.loads(b"[" + b",".join(payloads) + b"]")
    return rows


def _split_objects(payloads: bytes) -> list[bytes]:
    """Concatenated JSON objects one by one, minding strings (which may hold braces)."""
    out, depth, start, in_string, escaped = [], 0, 0, False, False
    for i, ch in enumerate(payloads):
        if in_string:
            if escaped:
                escaped = False
            elif ch == 0x5C:  # backslash
                escaped = True
            elif ch == 0x22:
                in_string = False
        elif ch == 0x22:
            in_string = True
        elif ch == 0x7B:
            depth += 1
        elif ch == 0x7D:
            depth -= 1
            if depth == 0:
                out.append(payloads[start : i + 1])
                start = i + 1
    return out


def json_objects(parts: list[bytes], braces_in_strings: bool = True) -> list[dict[str, Any]]:
    """Decode a topic's payloads (`read_topic_bytes`): concatenated JSON objects, or messages
    of a fixed protobuf layout when the parts say so. With `braces_in_strings` False (a topic
    whose strings never hold braces, like /can) the JSON boundaries are found by one byte
    replace."""
    layout = getattr(parts, "message", None)
    if layout is not None:
        decoded: list[dict[str, Any]] = layout.dicts(b"".join(parts))
        return decoded
    joined = b"".join(parts)
    if not joined:
        return []
    if braces_in_strings:
        return decode_rows(_split_objects(joined))
    if joined.endswith(b"\n"):
        commas = joined.replace(b"}\n{", b"},{")
    else:
        commas = joined.replace(b"}{", b"},{")  # a file from before payloads ended in a newline
    rows: list[dict[str, Any]] = orjson.loads(b"[" + commas + b"]")
    return rows


# `{"id":` + up to 10 digits + `,"dlc":` + up to 2 digits + `,`
CAN_HEAD_WIDTH = 26
_DLC_KEY = b',"dlc":'


def _parse_digits(rows: Any, start: Any, most: int) -> tuple[Any, Any]:
    """The decimal numbers starting at column `start` of each row (one column for all rows,
    or one for each) and how many digits each has."""
    import numpy as np

    n = rows.shape[0]
    value = np.zeros(n, dtype=np.int64)
    ndigits = np.zeros(n, dtype=np.int64)
    going = np.ones(n, dtype=bool)
    fixed = np.ndim(start) == 0
    for j in range(most):
        if fixed:
            byte = rows[:, start + j]
        else:
            byte = rows[np.arange(n), np.minimum(start + j, rows.shape[1] - 1)]
        going &= (byte >= 0x30) & (byte <= 0x39)
        value = np.where(going, value * 10 + (byte.astype(np.int64) - 0x30), value)
        ndigits += going
    return value, ndigits


def can_frames_by_id(heads: list[bytes]) -> dict[int, tuple[int, int]] | None:
    """{frame id: (frames, payload bytes of its first frame)} from /can payloads' heads
    (`read_topic_bytes(..., heads={CAN: CAN_HEAD_WIDTH})`), parsed as arrays a chunk at a
    time (small arrays: memory the process already has): the id's digits right after
    `{"id":`, the length's after `,"dlc":`. None for a file whose /can payloads do not start
    so (written before they did): read them whole then."""
    import numpy as np

    from rtctl.telemetry.topics import CAN_HEAD

    found: dict[int, tuple[int, int]] = {}
    for part in heads:
        rows = np.frombuffer(part, dtype=np.uint8).reshape(-1, CAN_HEAD_WIDTH)
        if not rows.size:
            continue
        ids, ndigits = _parse_digits(rows, len(CAN_HEAD), 10)
        dlc_at = len(CAN_HEAD) + ndigits
        lead = bytes(rows[0, : len(CAN_HEAD)])
        if lead != CAN_HEAD or bytes(rows[0, dlc_at[0] : dlc_at[0] + len(_DLC_KEY)]) != _DLC_KEY:
            return None
        lengths, _ = _parse_digits(rows, dlc_at + len(_DLC_KEY), 2)
        unique, first, counts = np.unique(ids, return_index=True, return_counts=True)
        for fid, at, n in zip(unique.tolist(), first.tolist(), counts.tolist(), strict=True):
            seen, length = found.get(fid, (0, int(lengths[at])))
            found[fid] = (seen + n, length)
    return found
