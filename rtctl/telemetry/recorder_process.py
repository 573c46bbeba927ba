"""The recorder process: it drains the run's shared-memory rings into an MCAP file, takes the
events and parameter changes from its pipe, streams to Rerun when asked, and flushes the file
twice a second so a process killed outright leaves everything up to the last flush readable.
MCAP encoding, JSON and zstd compression all happen here, on the other core, away from the
loop's GIL. Its handle in the run's process is rtctl.telemetry.recorder.Recorder.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import orjson

from rtctl.config.rerun_mode import Off, RerunMode
from rtctl.telemetry import topics
from rtctl.telemetry.ring import RingSpec, ShmRing

BATCH_ROWS = 512  # rows taken from one ring before looking at the others
IDLE_SLEEP_S = 0.002
# The file is flushed (chunk closed, written, OS buffers flushed) at least this often, so a
# process killed outright leaves everything up to the last flush readable.
FLUSH_INTERVAL_S = 0.5
CHUNK_BYTES = 1 << 20  # uncompressed, as the mcap libraries default
OFF = Off()


class _GuardedFile(io.RawIOBase):
    """The file the MCAP writer writes through, keeping the first OSError it met: the writer
    reports a failed write only as "a write method failed", and the reason a user needs
    ("No space left on device") would be lost."""

    def __init__(self, path: str) -> None:
        super().__init__()
        self._file = open(path, "wb")  # noqa: SIM115 (closed in close)
        self.error: OSError | None = None

    def _guard(self, call: Callable[..., Any], *args: Any) -> Any:
        try:
            return call(*args)
        except OSError as exc:
            if self.error is None:
                self.error = exc
            raise

    def write(self, data: Any) -> int:
        written: int = self._guard(self._file.write, data)
        return written

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        position: int = self._guard(self._file.seek, offset, whence)
        return position

    def tell(self) -> int:
        position: int = self._guard(self._file.tell)
        return position

    def flush(self) -> None:
        if not self._file.closed:  # RawIOBase.close flushes, after ours has closed the file
            self._guard(self._file.flush)

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def close(self) -> None:
        with contextlib.suppress(OSError):  # the error, if any, is already kept
            self._file.close()
        super().close()


class _WriterErrors(logging.Handler):
    """The MCAP writer logs, rather than raises, a write that fails while logging a message;
    keep the first such report for the failure message and print nothing."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.first: str | None = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.first is None:
            self.first = record.getMessage()


class _McapSink:
    """MCAP through the Foxglove SDK's writer (Rust): about 1 µs a message, where the mcap
    package's pure-Python writer takes about 6 µs, and a lockstep run writes 7 messages a
    cycle at 20 000 cycles a second. A chunk closes at CHUNK_BYTES or at the next `flush`
    (every FLUSH_INTERVAL_S), whichever comes first: what a killed process can lose.

    The writer logs, rather than raises, a write that fails inside `write`; `error()` tells,
    and the recorder asks after each block."""

    def __init__(self, path: str, metadata: dict[str, str], time_base_ns: int) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._errors = _WriterErrors()
        log = logging.getLogger("foxglove")
        log.addHandler(self._errors)
        log.propagate = False
        self.path = path
        self._file = _GuardedFile(path)
        self._context = foxglove.Context()
        self.channels: dict[str, Callable[..., None]] = {}
        self.counts: dict[str, int] = {}
        try:
            self.writer = foxglove.open_mcap(
                self._file,
                context=self._context,
                writer_options=MCAPWriteOptions(
                    compression=MCAPCompression.Zstd,
                    chunk_size=CHUNK_BYTES,
                    compression_threads=0,  # this process is the logger's one core
                ),
            )
            channels = [
                foxglove.Channel(
                    topic,
                    schema=foxglove.Schema(
                        name=message.full_name,
                        encoding="protobuf",
                        data=message.descriptor_set(),
                    ),
                    message_encoding="protobuf",
                    context=self._context,
                    metadata={
                        name: topics.DESCRIPTIONS[name]
                        for name, _ in message.fields
                        if name in topics.DESCRIPTIONS
                    },
                )
                for topic, message in topics.MESSAGES.items()
            ] + [
                foxglove.Channel(
                    topic,
                    schema=foxglove.Schema(name=name, encoding="jsonschema", data=schema),
                    message_encoding="json",
                    context=self._context,
                )
                for topic, (name, schema) in topics.SCHEMAS.items()
            ]
            for channel in channels:
                # The base channel takes bytes as they are; Channel.log type-checks each call.
                self.channels[channel.topic()] = channel.base.log
                self.counts[channel.topic()] = 0
            self.writer.write_metadata("rtctl", metadata)
        except RuntimeError as exc:  # FoxgloveError: the start of the file could not be written
            raise OSError(self.error() or str(exc)) from None
        self.time_base_ns = time_base_ns

    def write(self, topic: str, t: float, payload: bytes) -> None:
        self.counts[topic] += 1
        self.channels[topic](payload, self.time_base_ns + round(t * 1e9))

    def error(self) -> str | None:
        """Why writing failed, if it did: the OS's reason when there is one."""
        if self._file.error is not None:
            return self._file.error.strerror or str(self._file.error)
        return self._errors.first

    def flush(self) -> None:
        try:
            self.writer.flush()
        except RuntimeError as exc:  # FoxgloveError
            raise OSError(self.error() or str(exc)) from None
        if (problem := self.error()) is not None:
            raise OSError(problem)

    def finish(self) -> None:
        try:
            self.writer.close()
        except RuntimeError as exc:
            raise OSError(self.error() or str(exc)) from None
        finally:
            self._file.close()


_ENCODE_CONTROL = topics.block_encoder(topics.CYCLE_RECORD, topics.CONTROL)
_ENCODE_TIMING = topics.block_encoder(topics.CYCLE_RECORD, topics.TIMING)
_ENCODE_PLANT = topics.block_encoder(topics.PLANT_RECORD, topics.PLANT)


def _write_messages(sink: _McapSink, topic: str, times: list[float], data: bytes) -> None:
    """A block's messages of one fixed-layout topic, encoded back to back in `data`."""
    write, size = sink.write, topics.MESSAGES[topic].size
    for i, t in enumerate(times):
        write(topic, t, data[i * size : (i + 1) * size])


def _write_cycles(sink: _McapSink, block: Any) -> None:
    times = block[:, 0].tolist()
    _write_messages(sink, topics.CONTROL, times, _ENCODE_CONTROL(block))
    _write_messages(sink, topics.TIMING, times, _ENCODE_TIMING(block))


def _write_plant(sink: _McapSink, block: Any) -> None:
    _write_messages(sink, topics.PLANT, block[:, 0].tolist(), _ENCODE_PLANT(block))


def _write_can(sink: _McapSink, block: Any) -> None:
    encode = topics.can_payload
    for t, fid, dlc, rx, _pad, data in block.tolist():
        # numpy's S8 drops trailing zero bytes; the DLC says how many there were.
        sink.write(topics.CAN, t, encode(t, fid, data.ljust(dlc, b"\0")[:dlc], rx))


def _to_rerun(stream: Any, writer: Any, block: Any) -> None:
    """A ring block as columns for the Rerun stream (the same columns replay reads)."""
    if writer is _write_cycles:
        stream.feed(
            "cycle",
            {name: block[:, i].copy() for i, name in enumerate(topics.CYCLE_FIELDS)},
            len(block),
        )
    elif writer is _write_plant:
        stream.feed(
            "plant",
            {name: block[:, i].copy() for i, name in enumerate(topics.PLANT_FIELDS)},
            len(block),
        )
    else:
        stream.feed("can", block["t"].copy(), len(block))


def recorder_main(
    path: str,
    metadata: dict[str, str],
    specs: dict[str, RingSpec | None],
    time_base_ns: int,
    conn: Connection,
    rerun: RerunMode = OFF,
    recording_name: str = "rtctl",
    nice: int = 0,
) -> None:
    """The process's body: open the file (or say why not, before the run starts), then drain
    until the parent says stop (or is gone), then finish the file and report the counts."""
    # Ctrl-C reaches the whole process group; the parent decides when this process stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Behind the loop on a shared core: side by side in real time, plain 10 s runs' wake p99
    # 152/221/139/191 µs with the recorder at nice 10 against 169/369/173/201 µs at 0.
    os.nice(nice)
    try:
        drain = _Drain(path, metadata, specs, time_base_ns, conn, rerun, recording_name)
    except OSError as exc:  # the file: refused before the run starts
        reason = exc.strerror or str(exc)
        conn.send_bytes(orjson.dumps({"error": f"recorder: cannot write {path}: {reason}"}))
        return
    except Exception as exc:  # report, don't die silently: the parent is waiting
        conn.send_bytes(orjson.dumps({"error": f"recorder: {exc}"}))
        return
    conn.send_bytes(orjson.dumps({"ok": True}))
    drain.run()
    counts = drain.finish()
    with contextlib.suppress(OSError):
        conn.send_bytes(orjson.dumps(counts))


class _Drain:
    """The rings into the file (and the Rerun stream), the pipe's events and changes beside
    them. A write that fails keeps the rings draining (the loop never sees them full) and
    tells the parent once."""

    def __init__(
        self,
        path: str,
        metadata: dict[str, str],
        specs: dict[str, RingSpec | None],
        time_base_ns: int,
        conn: Connection,
        rerun: RerunMode,
        recording_name: str,
    ) -> None:
        self.path = path
        self.conn = conn
        self.sink = _McapSink(path, metadata, time_base_ns)
        self.stream: Any = None
        if not isinstance(rerun, Off):
            from rtctl.telemetry.rerun_stream import RerunStream

            self.stream = RerunStream(rerun, recording_name)
        writers = (("cycle", _write_cycles), ("plant", _write_plant), ("can", _write_can))
        self.rings = [
            (ShmRing.attach(spec), writer)
            for key, writer in writers
            if (spec := specs[key]) is not None
        ]
        self.stopping = False
        self.failed = False

    def fail(self, reason: str) -> None:
        self.failed = True
        message = f"recorder: cannot write {self.path}: {reason}"
        self.conn.send_bytes(orjson.dumps({"error": message}))

    def run(self) -> None:
        next_flush = time.monotonic() + FLUSH_INTERVAL_S
        while True:
            # Rows pushed after this pass took from the rings but before it read "stop" are
            # still in them: only a pass that began already stopping, and found nothing, ends.
            drained_after_stop = self.stopping
            moved = self._take_rings()
            self._take_messages()
            now = time.monotonic()
            if now >= next_flush and not self.failed:
                next_flush = now + FLUSH_INTERVAL_S
                try:
                    self.sink.flush()
                except OSError as exc:
                    self.fail(str(exc))
            if not moved:
                if drained_after_stop:
                    break
                time.sleep(IDLE_SLEEP_S)

    def _take_rings(self) -> int:
        moved = 0
        for ring, writer in self.rings:
            block = ring.take(BATCH_ROWS)
            if len(block) and self.stream is not None:
                _to_rerun(self.stream, writer, block)
            if len(block) and not self.failed:
                writer(self.sink, block)
                if (problem := self.sink.error()) is not None:
                    self.fail(problem)
            moved += len(block)
        return moved

    def _take_messages(self) -> None:
        sink, stream = self.sink, self.stream
        try:
            while self.conn.poll():
                msg = orjson.loads(self.conn.recv_bytes())
                if msg["op"] == "stop":
                    self.stopping = True
                elif msg["op"] == "param":
                    if not self.failed:
                        del msg["op"]
                        sink.write(topics.PARAMS, msg["t"], topics.payload(msg))
                elif stream is not None or not self.failed:
                    if stream is not None:
                        stream.feed("event", msg, 1)
                    if self.failed:
                        continue
                    sink.write(
                        topics.EVENTS,
                        msg["t"],
                        topics.payload({k: msg[k] for k in ("t", "level", "kind", "message")}),
                    )
        except (EOFError, OSError):
            self.stopping = True  # the parent is gone (killed): finish the file with what is here

    def finish(self) -> dict[str, Any]:
        if not self.failed:
            with contextlib.suppress(OSError):  # a disk that filled at the very end
                self.sink.finish()
        for ring, _ in self.rings:
            ring.close()
        rerun_dropped = self.stream.close() if self.stream is not None else 0
        return {"messages": self.sink.counts, "rerun_dropped": rerun_dropped}
