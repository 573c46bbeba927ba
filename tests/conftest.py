"""Shared helpers: short runs of the real stack on the simulated bus, each on its own channel."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from rtctl.app.run import RunResult, execute
from rtctl.config import RunConfig, load_config

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def leaves_the_repository_root_alone() -> Iterator[None]:
    """A test that writes into the repository root (a file named after a port, a stray
    recording) fails: tests write under tmp_path."""
    before = set(REPO_ROOT.iterdir())
    yield
    stray = sorted(p.name for p in set(REPO_ROOT.iterdir()) - before)
    assert not stray, f"the test left {stray} in the repository root"


def config(*overrides: str) -> RunConfig:
    return load_config(None, [f"can.channel=test-{uuid.uuid4()}", *overrides])


def run(tmp_path: Path | None, *overrides: str, name: str = "run.mcap") -> RunResult:
    out = tmp_path / name if tmp_path is not None else None
    return execute(config(*overrides), out, record=out is not None)
