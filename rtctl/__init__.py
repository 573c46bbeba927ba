"""rtctl: a fixed-rate velocity controller with friction observers for a DC servo on CAN."""

import os
from importlib.metadata import PackageNotFoundError, version

if os.environ.get("RTCTL_INTERPRETED") == "1":
    # Run the hot path's sources even where a compiled build sits beside them (rtctl.native).
    from rtctl.native import prefer_sources

    prefer_sources()

try:
    __version__ = version("rtctl")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+source"

__all__ = ["__version__", "read_run"]


def __getattr__(name: str) -> object:
    # rtctl.read_run without importing the reading machinery for every `import rtctl`
    if name == "read_run":
        from rtctl.offline.runs import read_run

        return read_run
    raise AttributeError(f"module 'rtctl' has no attribute {name!r}")
