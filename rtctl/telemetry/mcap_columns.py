"""A topic's payloads as columns and rows: messages of the cycle topics' fixed protobuf
layout viewed as arrays, JSON topics parsed by Arrow (numbers) or orjson (rows), and /can
frames counted by id from their heads. The payloads come from rtctl.telemetry.mcap_format;
framings of older files are rtctl.telemetry.mcap_legacy's."""

from __future__ import annotations

from collections.abc import Iterable
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Any

import orjson

from rtctl.telemetry import mcap_legacy
from rtctl.telemetry.fixed_proto import FixedMessage, LayoutError
from rtctl.telemetry.mcap_format import TopicParts, topic_chunks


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
        for topic, layout, part in topic_chunks(path, wanted, t_from, t_to, widths):
            if topic in parsers:
                parsers[topic].feed(part, layout)
            else:
                parts[topic].message = layout
                parts[topic].append(part)
        return {topic: parser.result() for topic, parser in parsers.items()}, parts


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
        self._pending.append(mcap_legacy.delimited(part))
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
    rows: list[dict[str, Any]] = orjson.loads(b"[" + mcap_legacy.comma_separated(joined) + b"]")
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
