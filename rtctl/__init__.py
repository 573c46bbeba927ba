"""rtctl: a fixed-rate velocity controller with friction observers for a DC servo on CAN."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rtctl")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+source"

__all__ = ["__version__"]
