"""Command-line arguments checked at the edge, as the config is: each argument has a type with
its range, an output that cannot be written is refused before any work starts, and every
refusal is one line and exit status 2 (never a usage dump or a traceback)."""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from rtctl.config.rerun_mode import RerunMode, Save, parse_rerun_mode

MCAP_MAGIC = b"\x89MCAP0\r\n"


class ArgumentError(Exception):
    """An argument that was parsed but cannot be used (a file that is not what it should be)."""


class OneLineParser(argparse.ArgumentParser):
    """argparse, with its errors on one line: `rtctl: COMMAND: what was wrong`, exit 2."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix("rtctl").strip()
        self.exit(2, f"rtctl: {command + ': ' if command else ''}{message}\n")


def number(
    kind: type[int] | type[float],
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
) -> Callable[[str], float]:
    """An argparse type: an int or a finite float within the bounds given."""
    bounds = [f"{op} {v:g}" for op, v in ((">", gt), (">=", ge), ("<=", le)) if v is not None]
    wanted = ("an integer" if kind is int else "a number") + (
        " " + " and ".join(bounds) if bounds else ""
    )

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {wanted}, found {text!r}") from None
        if not math.isfinite(value) or (
            (gt is not None and not value > gt)
            or (ge is not None and not value >= ge)
            or (le is not None and not value <= le)
        ):
            raise argparse.ArgumentTypeError(f"expected {wanted}, found {text!r}")
        return value

    return parse


def rerun_mode(text: str) -> RerunMode:
    try:
        mode = parse_rerun_mode(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if isinstance(mode, Save):
        try:
            check_output_file(Path(mode.path))
        except ArgumentError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return mode


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_output_dir(path: Path) -> Path:
    """Make the folder if needed and prove a file can be written in it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise ArgumentError(f"cannot write into {path}: {_reason(exc)}") from None
    return path


def check_output_file(path: Path) -> Path:
    """Refuse a file that cannot be created: its folder cannot be made or written, or the path
    is a folder. Nothing is left behind by the check."""
    if path.is_dir():
        raise ArgumentError(f"cannot write {path}: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        existed = path.exists()
        with open(path, "ab"):
            pass
        if not existed:
            path.unlink()
    except OSError as exc:
        raise ArgumentError(f"cannot write {path}: {_reason(exc)}") from None
    return path


def check_mcap_file(path: Path) -> Path:
    """An existing, readable file that starts as an MCAP file does."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except IsADirectoryError:
        raise ArgumentError(f"{path} is a folder, not an MCAP file") from None
    except OSError as exc:
        raise ArgumentError(f"cannot read {path}: {_reason(exc)}") from None
    if head != MCAP_MAGIC:
        raise ArgumentError(f"{path} is not an MCAP file")
    return path


def refuse(command: str, message: str) -> int:
    print(f"rtctl: {command}: {message}", file=sys.stderr)
    return 2
