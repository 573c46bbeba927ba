"""Where the shipped configs live: config/ of the source tree, or its copy inside the installed
package (the wheel puts it at rtctl/_config)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def config_dir() -> Path:
    """The folder of shipped configs: inside the installed package, else the source tree."""
    packaged = Path(str(resources.files("rtctl"))) / "_config"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[2] / "config"
