"""Rerun views of a run, fed by batches of columns: the same code serves the live run (from the
recorder process) and `rtctl replay` (from an MCAP file), so what you see live and in replay
cannot drift apart.

Sinks are the typed modes of `rtctl.config.rerun_mode`; `serve` is turned into a connection
to a loopback server (`start_server`) by whoever starts the run or the replay.

Each batch is sent with `send_columns`, a call per entity per batch rather than per sample
(`rr.log` costs about 0.2 ms a sample, a fifth of the period).
"""

from __future__ import annotations

from typing import Any, assert_never

import numpy as np

from rtctl.config.rerun_mode import Connect, Off, RerunMode, Save, Serve, Spawn
from rtctl.errors import RecorderError


def start_server(port: int, timeout_s: float = 30.0) -> tuple[Any, str]:
    """A Rerun gRPC server bound to 127.0.0.1 (never to every interface), left running after
    the run so viewers can still connect; returns the process and the URL to connect to."""
    import socket
    import subprocess
    import sys
    import time
    from pathlib import Path

    rerun = Path(sys.executable).with_name("rerun")
    proc = subprocess.Popen(
        [
            str(rerun) if rerun.exists() else "rerun",
            "--serve-grpc",
            "--bind",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                raise RuntimeError(f"the Rerun server did not start on 127.0.0.1:{port}") from None
            time.sleep(0.1)
    return proc, f"rerun+http://127.0.0.1:{port}/proxy"


def serve_on_loopback(mode: RerunMode) -> tuple[RerunMode, Any | None, str | None]:
    """`serve`: start the loopback server and give back a connection to it, the server
    process and the URL viewers use; any other mode as it is, with neither. A server that
    will not start is a RecorderError."""
    if not isinstance(mode, Serve):
        return mode, None, None
    try:
        proc, url = start_server(mode.port)
    except RuntimeError as exc:
        raise RecorderError(str(exc)) from None
    return Connect(url), proc, url


def blueprint() -> Any:
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(
                origin="/velocity", name="reference vs measured (and true) velocity"
            ),
            rrb.TimeSeriesView(origin="/error", name="tracking error"),
            rrb.TimeSeriesView(origin="/friction", name="true vs estimated friction"),
            rrb.TimeSeriesView(origin="/command", name="PI and total command"),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="/timing", name="loop timing, µs"),
                rrb.TimeSeriesView(origin="/can", name="CAN frames per second"),
                rrb.TextLogView(origin="/events", name="events"),
            ),
        ),
        collapse_panels=True,
    )


class RerunLogger:
    def __init__(self, mode: RerunMode, recording_name: str) -> None:
        import rerun as rr

        self.rr = rr
        self.mode = mode
        if isinstance(mode, Off):
            return
        rr.init("rtctl", recording_id=recording_name, spawn=False)
        bp = blueprint()
        match mode:
            case Spawn():
                rr.spawn(default_blueprint=bp)
            case Connect(url):
                rr.connect_grpc(url, default_blueprint=bp)
            case Save(path):
                rr.save(path, default_blueprint=bp)
            case Serve():
                raise ValueError("serve is turned into connect by the caller (see start_server)")
            case _:
                assert_never(mode)

    @property
    def enabled(self) -> bool:
        return not isinstance(self.mode, Off)

    def _send(self, path: str, t: np.ndarray, cycle: np.ndarray | None, values: Any) -> None:
        rr = self.rr
        indexes = [rr.TimeColumn("t", duration=t)]
        if cycle is not None:
            indexes.append(rr.TimeColumn("cycle", sequence=cycle.astype(np.int64)))
        rr.send_columns(
            path,
            indexes=indexes,
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
        )

    def control(self, c: dict[str, np.ndarray]) -> None:
        if not self.enabled or c["t"].size == 0:
            return
        t, cycle = c["t"], c["cycle"]
        self._send("/velocity/reference", t, cycle, c["reference"])
        self._send("/velocity/measured", t, cycle, c["velocity"])
        self._send("/error", t, cycle, c["error"])
        self._send("/friction/estimated", t, cycle, c["u_comp"])
        self._send("/command/u_pi", t, cycle, c["u_pi"])
        self._send("/command/u", t, cycle, c["u"])

    def plant(self, p: dict[str, np.ndarray]) -> None:
        if not self.enabled or p["t"].size == 0:
            return
        self._send("/velocity/true", p["t"], None, p["velocity"])
        self._send("/friction/true", p["t"], None, p["friction"])

    def timing(self, tm: dict[str, np.ndarray]) -> None:
        if not self.enabled or tm["t"].size == 0:
            return
        t, cycle = tm["t"], tm["cycle"]
        self._send("/timing/wake_latency_us", t, cycle, tm["wake_latency_us"])
        self._send("/timing/compute_us", t, cycle, tm["compute_us"])
        self._send("/timing/sync_to_feedback_us", t, cycle, tm["sync_to_feedback_us"])
        self._send("/timing/overrun", t, cycle, tm["overrun"])

    def can_rate(self, t: np.ndarray, frame_t: np.ndarray) -> None:
        """Frames per second over each `t` bin end, from the frames' times."""
        if not self.enabled or t.size == 0:
            return
        upper = np.searchsorted(frame_t, t, side="right")
        lower = np.searchsorted(frame_t, t - CAN_RATE_WINDOW_S, side="right")
        self._send("/can/frames_per_s", t, None, (upper - lower) / CAN_RATE_WINDOW_S)

    def events(self, rows: list[dict[str, Any]]) -> None:
        if not self.enabled:
            return
        rr = self.rr
        levels = {
            "info": rr.TextLogLevel.INFO,
            "warning": rr.TextLogLevel.WARN,
            "error": rr.TextLogLevel.ERROR,
        }
        for e in rows:
            rr.set_time("t", duration=e["t"])
            rr.log(
                "/events",
                rr.TextLog(
                    f"{e['kind']}: {e['message']}",
                    level=levels.get(e["level"], rr.TextLogLevel.INFO),
                ),
            )

    def close(self) -> None:
        if self.enabled:
            self.rr.disconnect()


FEED_ROWS = 2000
FEED_INTERVAL_S = 0.05
CAN_RATE_EVERY = 100  # cycles between samples of the CAN frame rate
CAN_RATE_WINDOW_S = 0.1


def can_rate_bins(t: np.ndarray, cycle: np.ndarray) -> np.ndarray:
    """The times at which the CAN frame rate is sampled: every CAN_RATE_EVERY-th cycle."""
    bins: np.ndarray = t[cycle.astype(np.int64) % CAN_RATE_EVERY == CAN_RATE_EVERY - 1]
    return bins


class RerunStream:
    """The live run's Rerun feed, inside the recorder process: batches go through a bounded
    queue to a thread that sends them, so a slow or vanished viewer never holds up the MCAP
    file (nor, through it, the loop). When the queue is full a batch is dropped and its rows
    counted."""

    def __init__(self, mode: RerunMode, recording_name: str, depth: int = 256) -> None:
        import queue
        import threading

        self.logger = RerunLogger(mode, recording_name)
        self.dropped = 0
        self._queue: queue.Queue[tuple[str, Any] | None] = queue.Queue(maxsize=depth)
        self._full = queue.Full
        self._frames = np.empty(0)
        self._bins = np.empty(0)
        self._pending: dict[str, list[Any]] = {}
        self._pending_rows = 0
        self._last_feed = 0.0
        self._thread = threading.Thread(target=self._run, name="rerun", daemon=True)
        self._thread.start()

    def feed(self, kind: str, data: Any, rows: int) -> None:
        """Collect a batch; hand what was collected to the sending thread once it is a few
        hundred rows or 50 ms old (the viewer stays live, the calls stay few)."""
        import time

        if kind == "event":
            self._put(kind, data, rows)
            return
        self._pending.setdefault(kind, []).append(data)
        self._pending_rows += rows
        now = time.monotonic()
        if self._pending_rows >= FEED_ROWS or now - self._last_feed >= FEED_INTERVAL_S:
            self.flush(now)

    def flush(self, now: float | None = None) -> None:
        import time

        for kind, parts in self._pending.items():
            if kind == "can":
                merged: Any = np.concatenate(parts)
                rows = merged.size
            else:
                merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
                rows = merged["t"].size
            self._put(kind, merged, rows)
        self._pending = {}
        self._pending_rows = 0
        self._last_feed = time.monotonic() if now is None else now

    def _put(self, kind: str, data: Any, rows: int) -> None:
        try:
            self._queue.put_nowait((kind, data))
        except self._full:
            self.dropped += rows

    def _take(self) -> tuple[str, Any] | None:
        """The next item, merged with the items of the same kind already waiting behind it:
        fewer, longer batches when the thread falls behind (the cost is per call)."""
        item = self._queue.get()
        if item is None or item[0] == "event":
            return item
        kind, data = item
        merged = [data]
        while True:
            try:
                nxt = self._queue.queue[0]  # peek: only take what merges
            except IndexError:
                break
            if nxt is None or nxt[0] != kind:
                break
            merged.append(self._queue.get()[1])  # type: ignore[index]
        if len(merged) == 1:
            return kind, data
        if kind == "can":
            return kind, np.concatenate(merged)
        return kind, {k: np.concatenate([m[k] for m in merged]) for k in merged[0]}

    def _run(self) -> None:
        log = self.logger
        while (item := self._take()) is not None:
            kind, data = item
            try:
                if kind == "cycle":
                    log.control(data)
                    log.timing(data)
                    self._bins = np.concatenate(
                        (self._bins, can_rate_bins(data["t"], data["cycle"]))
                    )
                    self._can_rate(final=False)
                elif kind == "plant":
                    log.plant(data)
                elif kind == "can":
                    self._frames = np.concatenate((self._frames, data))
                    self._can_rate(final=False)
                else:
                    log.events([data])
            except Exception:  # a viewer that went away must not end the recording
                self.dropped += 1

    def _can_rate(self, final: bool) -> None:
        if not self._bins.size or not self._frames.size:
            return
        ready = self._bins if final else self._bins[self._bins <= self._frames[-1]]
        if ready.size:
            self.logger.can_rate(ready, self._frames)
            self._bins = self._bins[ready.size :]
            # keep only the frames a later bin's window can still reach
            self._frames = self._frames[self._frames > ready[-1] - CAN_RATE_WINDOW_S]

    def close(self, timeout_s: float = 10.0) -> int:
        import contextlib

        self.flush()
        with contextlib.suppress(self._full):
            self._queue.put(None, timeout=timeout_s)
        self._thread.join(timeout=timeout_s)
        if not self._thread.is_alive():
            self._can_rate(final=True)
            self.logger.close()
        return self.dropped


def replay(path: Any, mode: RerunMode, batch: int = 5000) -> dict[str, int]:
    """Feed an MCAP file (finished or not) to Rerun through the live run's logging code."""
    from pathlib import Path

    from rtctl.telemetry import topics
    from rtctl.telemetry.mcap_columns import json_objects, numeric_columns, read_topic_bytes

    path = Path(path)
    raw = read_topic_bytes(
        path, (topics.CONTROL, topics.PLANT, topics.TIMING, topics.EVENTS, topics.CAN)
    )
    logger = RerunLogger(mode, path.stem)
    c = numeric_columns(raw[topics.CONTROL], topics.CONTROL_FIELDS)
    p = numeric_columns(raw[topics.PLANT], topics.PLANT_FIELDS)
    tm = numeric_columns(raw[topics.TIMING], topics.TIMING_FIELDS)
    frame_t = numeric_columns(raw[topics.CAN], ("t",))["t"]
    for start in range(0, c["t"].size, batch):
        sl = slice(start, start + batch)
        logger.control({k: v[sl] for k, v in c.items()})
        logger.timing({k: v[sl] for k, v in tm.items()})
        logger.can_rate(can_rate_bins(c["t"][sl], c["cycle"][sl]), frame_t)
    for start in range(0, p["t"].size, batch):
        logger.plant({k: v[start : start + batch] for k, v in p.items()})
    events = json_objects(raw[topics.EVENTS])
    logger.events(events)
    logger.close()
    return {"cycles": int(c["t"].size), "events": len(events)}
