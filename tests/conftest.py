"""Shared helpers: short runs of the real stack on the simulated bus, each on its own channel."""

from __future__ import annotations

import uuid
from pathlib import Path

from rtctl.app.run import RunResult, execute
from rtctl.config import RunConfig, load_config


def config(*overrides: str) -> RunConfig:
    return load_config(None, [f"can.channel=test-{uuid.uuid4()}", *overrides])


def run(tmp_path: Path | None, *overrides: str, name: str = "run.mcap") -> RunResult:
    out = tmp_path / name if tmp_path is not None else None
    return execute(config(*overrides), out, record=out is not None)
