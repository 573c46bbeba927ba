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
    import struct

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
        except (McapError, EOFError, ValueError, struct.error):
            return  # a truncated tail (mcap's reader meets it as any of these): keep what was read


def read_topic(path: str | Path, topic: str) -> list[dict[str, Any]]:
    return [orjson.loads(data) for _, _, data in iter_records(path, [topic])]


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Metadata records by name. They sit between chunks, so only the top-level record framing
    is walked (mcap's readers would parse every message index on the way)."""
    import struct

    data = memoryview(Path(path).read_bytes())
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
# offsets, with no Python step per message; their JSON is then turned into numbers by C-level
# byte operations (see `numeric_columns`). It reads only the record framing and the fields of
# Channel, Chunk, MessageIndex and Footer records, and stops quietly at a truncated tail,
# keeping every complete chunk.

_MAGIC = b"\x89MCAP0\r\n"
_OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX = 0x04, 0x05, 0x06, 0x07
_OP_METADATA = 0x0C
_OP_FOOTER = 0x02
_MESSAGE_HEADER = 22  # channel id u16, sequence u32, log time u64, publish time u64


def _channels_in(records: memoryview, channels: dict[int, str], until: int | None = None) -> None:
    """Collect the Channel records among `records` (a chunk's, or the summary section's),
    stopping once channel `until` is known. A writer may put a channel's record anywhere
    before its first message: at the head of the first chunk, or in the chunk where the
    channel is first used; it is found early there, so the scan is short."""
    import struct

    pos = 0
    while pos + 9 <= len(records):
        op = records[pos]
        (length,) = struct.unpack_from("<Q", records, pos + 1)
        if op == _OP_CHANNEL:
            cid, _schema, tlen = struct.unpack_from("<HHI", records, pos + 9)
            channels[cid] = bytes(records[pos + 17 : pos + 17 + tlen]).decode()
            if cid == until:
                return
        pos += 9 + length


def _summary_channels(data: memoryview, channels: dict[int, str]) -> None:
    """The channels listed in a finished file's summary section; nothing for a file cut
    short (no footer)."""
    import struct

    footer = len(data) - 8 - 29  # Footer record (opcode, length, 20 bytes), then magic
    if footer < 8 or bytes(data[-8:]) != _MAGIC or data[footer] != _OP_FOOTER:
        return
    (summary_start,) = struct.unpack_from("<Q", data, footer + 9)
    if 8 <= summary_start < footer:
        _channels_in(data[summary_start:footer], channels)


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
    payloads = pc.take(spans, pa.array(np.arange(0, bounds.size, 2, dtype=np.int64)))
    _, value_offsets, data = payloads.buffers()
    end = int(np.frombuffer(value_offsets, dtype=np.int64)[-1])
    return bytes(memoryview(data)[:end])


def read_topic_bytes(
    path: str | Path,
    topics: Iterable[str],
    t_from: float | None = None,
    t_to: float | None = None,
) -> dict[str, list[bytes]]:
    """Each wanted topic's JSON payloads in file order, concatenated chunk by chunk
    (`{..}{..}...`, one bytes object per chunk: small pieces keep the later passes over them
    in the CPU's cache). `t_from`/`t_to` keep messages logged in that window, in seconds
    from the file's first message (the run's start)."""
    import struct

    import numpy as np
    import zstandard

    wanted = set(topics)
    parts: dict[str, list[bytes]] = {t: [] for t in wanted}
    data = memoryview(Path(path).read_bytes())
    if bytes(data[:8]) != _MAGIC:
        raise ValueError(f"{path} is not an MCAP file")
    channels: dict[int, str] = {}
    _summary_channels(data, channels)
    records: Any = None
    base: int | None = None
    lo = -1 if t_from is None else round(t_from * 1e9)
    hi = (1 << 64) - 1 if t_to is None else round(t_to * 1e9)
    pos, end = 8, len(data)
    while pos + 9 <= end:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        body, nxt = pos + 9, pos + 9 + length
        if nxt > end:
            break  # truncated: keep what came before
        if op == _OP_CHUNK:
            (usize,) = struct.unpack_from("<Q", data, body + 16)
            (clen,) = struct.unpack_from("<I", data, body + 28)
            compression = bytes(data[body + 32 : body + 32 + clen])
            rpos = body + 32 + clen
            (rlen,) = struct.unpack_from("<Q", data, rpos)
            raw = data[rpos + 8 : rpos + 8 + rlen]
            if compression == b"zstd":
                raw = memoryview(
                    zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
                )
            elif compression:
                raise ValueError(f"unsupported chunk compression {compression!r}")
            if base is None:
                (base,) = struct.unpack_from("<Q", data, body)  # its first message's time
            records = np.frombuffer(raw, dtype=np.uint8)
        elif op == _OP_MESSAGE_INDEX and records is not None:
            (cid,) = struct.unpack_from("<H", data, body)
            if cid not in channels:
                _channels_in(memoryview(records), channels, until=cid)
            topic = channels.get(cid)
            if topic in wanted:
                (nbytes,) = struct.unpack_from("<I", data, body + 2)
                entries = np.frombuffer(data[body + 6 : body + 6 + nbytes], dtype="<u8")
                since_start = entries[0::2].astype(np.int64) - np.int64(base or 0)
                keep = (since_start >= lo) & (since_start <= hi)
                offsets = entries[1::2][keep].astype(np.int64)
                parts[topic].append(_gather(records, np.sort(offsets)))
        pos = nxt
    return parts


def numeric_columns(parts: list[bytes], fields: tuple[str, ...]) -> dict[str, Any]:
    """Columns of concatenated JSON objects (`{..}{..}`) with numeric or boolean values, as
    float arrays, parsed by Arrow's C++ JSON reader (pyarrow comes with rerun-sdk): it turns a
    500 s run's 500 000 /control messages into columns in about a second, where Python-level
    decoding would take ten."""
    import io

    import numpy as np
    import pyarrow as pa
    import pyarrow.json as pj

    text = b"\n".join(p.replace(b"}{", b"}\n{") for p in parts if p)
    if not text:
        return {name: np.empty(0) for name in fields}
    # Types are inferred: orjson writes every float with a decimal point and every integer
    # without, so a column keeps one type throughout; booleans become 0/1 below.
    try:
        table = pj.read_json(io.BytesIO(text), read_options=pj.ReadOptions(block_size=1 << 24))
        return {
            name: np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)
            for name in fields
        }
    except (pa.ArrowInvalid, KeyError) as exc:
        raise ValueError(f"payloads do not parse as columns {fields}: {exc}") from None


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
    """Decode concatenated JSON objects. With `braces_in_strings` False (a topic whose strings
    never hold braces, like /can) the boundaries are found by one byte replace."""
    joined = b"".join(parts)
    if not joined:
        return []
    if braces_in_strings:
        return decode_rows(_split_objects(joined))
    rows: list[dict[str, Any]] = orjson.loads(b"[" + joined.replace(b"}{", b"},{") + b"]")
    return rows
