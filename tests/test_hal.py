"""The lifecycle every backend inherits from HardwareBase, held on a backend that records which
of its own steps ran."""

from __future__ import annotations

import pytest

from rtctl.core.hal import HardwareBase, Status
from rtctl.errors import HardwareError


class StepRecorder(HardwareBase):
    def __init__(self) -> None:
        super().__init__()
        self.steps: list[str] = []

    def _configure(self) -> None:
        self.steps.append("configure")

    def _activate(self) -> None:
        self.steps.append("activate")

    def _read(self) -> Status:
        self.steps.append("read")
        return Status.OK

    def _write(self, command: float) -> Status:
        self.steps.append(f"write {command:g}")
        return Status.OK

    def _deactivate(self) -> None:
        self.steps.append("deactivate")

    def _shutdown(self) -> None:
        self.steps.append("shutdown")


def test_activate_before_configure_is_an_error_and_nothing_runs() -> None:
    hw = StepRecorder()
    with pytest.raises(HardwareError, match="activate before configure"):
        hw.activate()
    assert hw.steps == [] and not hw.active


def test_reads_before_configure_and_writes_while_inactive_are_refused_not_raised() -> None:
    hw = StepRecorder()
    assert hw.read() == Status.INACTIVE
    hw.configure()
    assert hw.read() == Status.OK
    assert hw.write(1.0) == Status.INACTIVE
    assert hw.counters.refused_commands == 1
    hw.activate()
    assert hw.write(2.0) == Status.OK
    hw.deactivate()
    assert hw.write(3.0) == Status.INACTIVE
    assert hw.counters.refused_commands == 2
    assert hw.steps == ["configure", "read", "activate", "write 2", "deactivate"]


def test_configure_twice_configures_once() -> None:
    hw = StepRecorder()
    hw.configure()
    hw.configure()
    assert hw.steps == ["configure"]


def test_shutdown_deactivates_first_runs_once_and_nothing_comes_after() -> None:
    hw = StepRecorder()
    hw.configure()
    hw.activate()
    hw.shutdown()
    hw.shutdown()
    assert hw.steps == ["configure", "activate", "deactivate", "shutdown"]
    assert not hw.active and hw.read() == Status.INACTIVE
    with pytest.raises(HardwareError, match="shut down"):
        hw.configure()


def test_shutdown_of_a_backend_never_configured_touches_nothing() -> None:
    hw = StepRecorder()
    hw.shutdown()
    assert hw.steps == []


def test_a_with_block_shuts_down_however_it_ends() -> None:
    hw = StepRecorder()
    with pytest.raises(RuntimeError), hw:
        hw.configure()
        hw.activate()
        raise RuntimeError("the block failed")
    assert hw.steps[-2:] == ["deactivate", "shutdown"]
    with StepRecorder() as clean:
        clean.configure()
    assert clean.steps == ["configure", "deactivate", "shutdown"]
