"""Where a sweep's runs execute: worker processes on this machine, or Ray tasks.

An engine takes the planned runs and reports each one once, as it finishes, through
`report(run, row, None)` with the run's metrics row or `report(run, None, reason)` when it
failed. A run that raises is recorded as failed at once (lockstep runs are deterministic:
running it again would raise again); a worker that dies under a run is retried once, then
the run is recorded as failed with the reason. Both engines run the same `run_one`, so the
metrics are bit-identical whichever ran them.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import socket
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from rtctl.errors import ConfigFileError

if TYPE_CHECKING:
    from rtctl.config import RunConfig

METRICS = (
    "true_mse",
    "max_abs_true_error",
    "mse",
    "max_abs_error",
    "near_zero_true_mse",
    "near_zero_mse",
    "near_zero_cycles",
    "cycles",
    "enabled_cycles",
    "saturated_cycles",
    "overruns",
    "lost_feedback",
)


@dataclass(frozen=True)
class PlannedRun:
    """One run of a sweep, as the engines get it. Defined here, not with the planning
    (rtctl.app.sweep), so that a worker unpickling it imports only what a run needs."""

    run_id: str
    config: RunConfig
    swept: dict[str, Any]  # the varied keys (and reference.seed) to their values
    keep_mcap: bool


Report = Callable[[PlannedRun, "dict[str, Any] | None", "str | None"], None]


def run_one(run: PlannedRun, mcap_dir: str) -> dict[str, Any]:
    """One run, its metrics as a row: what every engine's worker executes."""
    from rtctl.app.run import execute

    t0 = time.perf_counter()
    out = Path(mcap_dir) / f"{run.run_id}.mcap" if run.keep_mcap else None
    result = execute(run.config, out, record=out is not None)
    s = result.stats
    row: dict[str, Any] = {name: getattr(s, name) for name in METRICS}
    row.update(
        {
            "run_id": run.run_id,
            "status": "ok",
            "stop_reason": s.stop_reason,
            "wall_s": time.perf_counter() - t0,
            "error": None,
            "finished_at": time.time(),
            "mcap": str(out) if out else None,
        }
    )
    return row


class Engine(Protocol):
    name: str

    def execute(self, runs: list[PlannedRun], mcap_dir: str, report: Report) -> None: ...


@dataclass
class LocalEngine:
    """One spawned worker process per core (or `jobs`).

    A worker that dies breaks the whole process pool, and every run in it at that moment
    fails alike (the pool kills the other workers too), so the pool is fed only `jobs` runs
    at a time: at a break, exactly the runs that were in flight are suspects. Each is then
    run alone, in a process of its own, where a death is its own: a run that dies alone is
    retried alone once, then recorded as failed."""

    jobs: int
    name: str = "local"

    def execute(self, runs: list[PlannedRun], mcap_dir: str, report: Report) -> None:
        queue = list(reversed(runs))  # popped from the end: in the spec's order
        context = mp.get_context("spawn")
        while queue:
            suspects: list[PlannedRun] = []
            with ProcessPoolExecutor(max_workers=self.jobs, mp_context=context) as pool:
                futures: dict[Future[dict[str, Any]], PlannedRun] = {}
                while queue or futures:
                    while queue and len(futures) < self.jobs:
                        run = queue.pop()
                        futures[pool.submit(run_one, run, mcap_dir)] = run
                    finished_now, _ = wait(futures, return_when=FIRST_COMPLETED)
                    for future in finished_now:
                        run = futures.pop(future)
                        try:
                            report(run, future.result(), None)
                        except BrokenProcessPool:
                            suspects.append(run)
                        except Exception as exc:  # the run itself raised
                            report(run, None, f"{type(exc).__name__}: {exc}")
                    if suspects:
                        suspects += futures.values()  # in flight when the pool broke
                        break
            for run in suspects:
                self._alone(run, mcap_dir, report, context)

    @staticmethod
    def _alone(run: PlannedRun, mcap_dir: str, report: Report, context: Any) -> None:
        for attempt in (1, 2):
            with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
                try:
                    report(run, pool.submit(run_one, run, mcap_dir).result(), None)
                    return
                except BrokenProcessPool as exc:
                    if attempt == 2:
                        report(run, None, f"worker died twice: {exc}")
                except Exception as exc:  # the run itself raised
                    report(run, None, f"{type(exc).__name__}: {exc}")
                    return


@dataclass
class RayEngine:
    """One Ray task a run. With no address, a local Ray cluster of `jobs` CPUs of the
    sweep's own, for its lifetime (a cluster already running here is left alone); `auto`,
    HOST:PORT or `ray://HOST:PORT` joins a running cluster, whose nodes need rtctl
    installed (the same version: a run's config is pickled to them)."""

    address: str | None
    jobs: int
    name: str = "ray"

    @contextlib.contextmanager
    def session(self) -> Iterator[None]:
        """Ray up for a caller that executes many batches (autotune), so each batch does not
        start or join the cluster and leave it again (seconds each)."""
        ray = import_ray()
        started_here = not ray.is_initialized()
        if started_here:
            self._init(ray)
        try:
            yield
        finally:
            if started_here:
                ray.shutdown()

    def execute(self, runs: list[PlannedRun], mcap_dir: str, report: Report) -> None:
        with self.session():  # within a caller's session, Ray is already up: kept so
            self._run_all(import_ray(), runs, mcap_dir, report)

    def _init(self, ray: Any) -> None:
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if self.address is None:
            # "local": a cluster of the sweep's own, even where `ray start` left one
            # running (which a bare ray.init() would join, and refuse num_cpus for).
            options["num_cpus"] = self.jobs
        try:
            ray.init(address=self.address or "local", **options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = self.address or "a local cluster"
            first = (str(exc).strip().splitlines() or [""])[0]
            raise ConfigFileError(
                f"sweep: --engine ray: cannot start or join {where}: {type(exc).__name__}: {first}"
            ) from None

    def _run_all(self, ray: Any, runs: list[PlannedRun], mcap_dir: str, report: Report) -> None:
        # max_retries covers a worker that dies (a system failure); an exception the
        # run raises is not retried (retry_exceptions=False), as on the local engine.
        task = ray.remote(num_cpus=1, max_retries=1, retry_exceptions=False)(run_one)
        run_of = {task.remote(r, mcap_dir): r for r in runs}
        pending = list(run_of)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                run = run_of.pop(ref)
                try:
                    report(run, ray.get(ref), None)
                except ray.exceptions.WorkerCrashedError as exc:
                    report(run, None, f"worker died twice: {exc}")
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause
                    report(run, None, f"{type(cause).__name__}: {cause}")


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigFileError("sweep: --engine ray needs Ray: pip install 'rtctl[ray]'") from None
    return ray


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail at once on a HOST:PORT (or ray://HOST:PORT) where nothing listens: Ray itself
    retries such an address for minutes before it gives up. `auto` is Ray's to resolve (it
    fails fast when no cluster was started here)."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigFileError(
            f"sweep: --address: expected auto, HOST:PORT or ray://HOST:PORT, found {address!r}"
        )
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigFileError(
            f"sweep: --address {address}: nothing answers there ({reason}); "
            "start one with `ray start --head`, or pass --address auto for the one started here"
        ) from None


def make_engine(name: str, jobs: int, address: str | None) -> Engine:
    if name == "local":
        if address is not None:
            raise ConfigFileError("sweep: --address is for --engine ray")
        return LocalEngine(jobs)
    if name == "ray":
        import_ray()  # before anything runs: a missing extra is a one-line error
        if address is not None:
            check_reachable(address)
        return RayEngine(address, jobs)
    raise ConfigFileError(f"sweep: --engine: expected local or ray, found {name!r}")
