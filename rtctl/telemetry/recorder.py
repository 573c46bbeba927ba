"""The recorder's handle in the run's own process: the rings the loop writes, and the recorder
process (rtctl.telemetry.recorder_process) that drains them into an MCAP file.

In real time the loop never waits on it: rows go through shared-memory rings (see ring.py)
and the rare events through a pipe; a full ring drops and counts. In lockstep, where time is
virtual and may wait, the loop waits for room instead (`wait_for_room`), so nothing is lost
however far the loop outruns the writer. MCAP encoding, JSON and zstd compression all happen
here, on the other core, away from the loop's GIL.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import orjson

from rtctl.config.rerun_mode import Off, RerunMode
from rtctl.errors import RecorderError
from rtctl.telemetry import topics
from rtctl.telemetry.recorder_process import recorder_main
from rtctl.telemetry.ring import ShmRing

OFF = Off()

# Frames one cycle can log, at most: SYNC, command and heartbeat sent; feedback, a duplicate,
# a delayed one, status, heartbeat and an error frame received. Lockstep pacing keeps room
# for this many per cycle.
FRAMES_PER_CYCLE = 16
PACE_SLEEP_S = 0.0005


@dataclass
class RecorderStats:
    path: str
    messages: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    failure: str | None = None
    rerun_dropped: int = 0  # rows not streamed to Rerun (slow or absent viewer); MCAP has all


def check_writable(path: Path) -> None:
    """Fail before the run starts if the MCAP cannot be created where asked."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb"):
            pass
    except OSError as exc:
        raise RecorderError(f"cannot write {path}: {exc.strerror}") from None


# The packages a run's main module imports that are worth importing once in the fork server
# (side-effect free on import; the fork server drops a module that fails to import).
PRELOADED = frozenset({"rtctl", "numpy", "scipy", "mcap", "can", "yaml", "orjson", "zstandard"})


def process_context(
    method: str | None = None,
) -> mp.context.SpawnContext | mp.context.ForkServerContext:
    """How the recorder process starts: forked from a fork server (a clean single-threaded
    process started once, with the recorder's modules imported), where the platform has one;
    else spawned. A spawned recorder imports Python and the run's main module afresh each
    time, 0.2-1.1 s a run (a quarter of an identification's wall time, four experiments);
    one forked from the server starts in about 25 ms (tools/recorder_start.py). Neither
    inherits the loop's threads, locks or locked memory, as a plain fork would. `method`
    ("spawn" or "forkserver") overrides the choice."""
    if method == "spawn" or "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    # Each child still imports the main module afresh, as a spawned one does (Python 3.11's
    # server never preloads it: it is not given the main module's path), a second with
    # scipy; what that import pulls in is cheap where the server has it already. So the
    # server, started by the first recorder, imports what this process has of PRELOADED.
    loaded = (m for m in sys.modules if m.split(".")[0] in PRELOADED and "._" not in m)
    ctx.set_forkserver_preload(["rtctl.telemetry.recorder_process", *sorted(loaded)])
    return ctx


class Recorder:
    """Owns the rings and the recorder process (parent side)."""

    def __init__(
        self,
        path: Path,
        metadata: dict[str, str],
        *,
        cycle_capacity: int,
        can_capacity: int,
        with_plant: bool,
        with_can: bool,
        time_base_ns: int,
        rerun: RerunMode = OFF,
        recording_name: str = "rtctl",
        nice: int = 0,
        start_method: str | None = None,
    ) -> None:
        check_writable(path)
        self.path = path
        self.cycle = ShmRing.create(topics.CYCLE_LAYOUT, cycle_capacity)
        self.plant = ShmRing.create(topics.PLANT_LAYOUT, cycle_capacity) if with_plant else None
        self.can = ShmRing.create(topics.CAN_LAYOUT, can_capacity) if with_can else None
        ctx = process_context(start_method)
        self._conn, child_conn = ctx.Pipe()
        specs = {
            "cycle": self.cycle.spec,
            "plant": self.plant.spec if self.plant else None,
            "can": self.can.spec if self.can else None,
        }
        self._process = ctx.Process(
            target=recorder_main,
            name="rtctl-recorder",
            daemon=True,
            args=(
                str(path),
                metadata,
                specs,
                time_base_ns,
                child_conn,
                rerun,
                recording_name,
                nice,
            ),
        )
        self._closed = False
        self._failure: str | None = None

    def failure(self) -> str | None:
        """Why the recorder stopped writing, if it did (a full disk, say); None while all is
        well. Cheap enough to ask every few dozen cycles."""
        if self._failure is None and not self._closed and self._conn.poll():
            try:
                reply = orjson.loads(self._conn.recv_bytes())
            except (EOFError, OSError):
                reply = {"error": "recorder: the recorder process died"}
            self._failure = str(reply.get("error", "recorder: unexpected message"))
        return self._failure

    def room(self) -> int:
        """Cycles the loop can run before some ring could fill (a cycle writes one cycle row,
        one plant row and at most FRAMES_PER_CYCLE frames)."""
        free = self.cycle.free()
        if self.plant is not None:
            free = min(free, self.plant.free())
        if self.can is not None:
            free = min(free, self.can.free() // FRAMES_PER_CYCLE)
        return free

    def wait_for_room(self) -> int:
        """Lockstep's pace (LockstepClock): return at once while the rings have room, else
        wait until the recorder has freed a quarter of them, so that a loop faster than its
        logger runs in bursts instead of polling every cycle. Returns the cycles that may run
        before asking again. A failed or dead recorder is not waited for: the loop learns of
        the failure from `failure()` and stops."""
        room = self.room()
        if room > 1:
            return room - 1
        wanted = max(2, self.cycle.capacity // 4)
        while room < wanted:
            if self.failure() is not None or not self._process.is_alive():
                return max(room - 1, 1)
            time.sleep(PACE_SLEEP_S)
            room = self.room()
        return room - 1

    def _release(self) -> None:
        for ring in (self.cycle, self.plant, self.can):
            if ring is not None:
                ring.close()
        self._conn.close()

    def start(self) -> None:
        """Start the process and wait until its file is open, so that an error surfaces
        before the loop starts; on failure everything is released."""
        try:
            self._process.start()
            if not self._conn.poll(30.0):
                raise RecorderError("the recorder process did not start in 30 s")
            reply = orjson.loads(self._conn.recv_bytes())
        except (EOFError, OSError) as exc:
            self.close()
            raise RecorderError(f"the recorder process died at start: {exc!r}") from None
        except RecorderError:
            self.close()
            raise
        if reply.get("error"):
            self.close()
            raise RecorderError(reply["error"])

    def event(self, t: float, level: str, kind: str, message: str) -> None:
        if not self._closed:
            self._conn.send_bytes(
                orjson.dumps(
                    {"op": "event", "t": t, "level": level, "kind": kind, "message": message}
                )
            )

    def param(
        self,
        t: float,
        cycle: int,
        key: str,
        old: object,
        new: object,
        source: str,
        received_t: float | None,
    ) -> None:
        """One setting changed at `cycle` (a /params record)."""
        if not self._closed:
            self._conn.send_bytes(
                orjson.dumps(
                    {
                        "op": "param",
                        "t": t,
                        "cycle": cycle,
                        "key": key,
                        "old": old,
                        "new": new,
                        "source": source,
                        "received_t": received_t,
                    }
                )
            )

    def close(
        self, abort_if: Callable[[], bool] | None = None, timeout_s: float = 120.0
    ) -> RecorderStats:
        """Drain everything, finish the file, and stop the process; if `abort_if` turns true
        while waiting (a second Ctrl-C), stop it at once instead: the file keeps what was
        flushed."""
        stats = RecorderStats(str(self.path))
        if self._closed:
            return stats
        self._closed = True
        try:
            if self._process.is_alive():
                try:
                    self._conn.send_bytes(orjson.dumps({"op": "stop"}))
                    deadline = time.monotonic() + timeout_s
                    while time.monotonic() < deadline:
                        if abort_if is not None and abort_if():
                            self._process.kill()
                            break
                        if not self._conn.poll(0.1):
                            continue
                        reply = orjson.loads(self._conn.recv_bytes())
                        if "messages" in reply:
                            stats.messages = reply["messages"]
                            stats.rerun_dropped = reply.get("rerun_dropped", 0)
                            break
                        self._failure = self._failure or reply.get("error")
                except (EOFError, OSError):
                    pass  # the process is gone; what it flushed is on disk
            if self._process.pid is not None:
                self._process.join(timeout=10.0)
                if self._process.is_alive():
                    self._process.kill()
        finally:
            stats.failure = self._failure
            for name, ring in (("cycle", self.cycle), ("plant", self.plant), ("can", self.can)):
                if ring is not None:
                    stats.dropped[name] = ring.dropped
            self._release()
        return stats
