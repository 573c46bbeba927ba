"""The compiled hot path: which modules tools/build_native.py compiles to C with mypyc, and
whether this process runs them compiled or interpreted.

Compiling changes nothing but speed: the modules are the same typed source, mypyc translates
it to C, and the C extension sits beside the .py file, where Python's import system prefers it
(RTCTL_INTERPRETED=1 runs the sources anyway, to compare). A compiled module whose source has
changed since it was built would silently run the old code, so the build records each
source's hash and `check_fresh` refuses a stale build with what to do about it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import json
import sys
from pathlib import Path

from rtctl.errors import RtctlError

# The modules a lockstep cycle runs through, the loop to the simulated rig and back, and the
# breakaway fit's integrator, which one identification calls thousands of times. Modules
# that only set up, record or analyse stay interpreted: their time is not per cycle.
HOT_PATH = (
    "rtctl.core.clocks",
    "rtctl.core.controllers",
    "rtctl.core.estimators",
    "rtctl.core.hal",
    "rtctl.core.loop",
    "rtctl.core.observers",
    "rtctl.core.plant",
    "rtctl.core.references",
    "rtctl.core.safety",
    "rtctl.core.stats",
    "rtctl.core.timing",
    "rtctl.friction.models",
    "rtctl.protocol.cia402",
    "rtctl.protocol.codec",
    "rtctl.protocol.crc",
    "rtctl.protocol.testbed_codecs",
    "drivers.can_servo",
    "drivers.cia402_drive",
    "drivers.cia402_states",
    "sim.cia402_drive",
    "sim.cia402_drive_settings",
    "sim.cia402_pdos",
    "sim.direct",
    "sim.faults",
    "sim.rig_device",
    "sim.wire",
    "rtctl.offline.breakaway_ode",
)

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = ROOT / "build" / "native-manifest.json"


class StaleBuildError(RtctlError):
    """A compiled module is older than its source."""


def prefer_sources() -> None:
    """From now on, import a module's .py where a compiled extension sits beside it: the
    interpreted hot path without removing the build (RTCTL_INTERPRETED=1 does this as rtctl
    is imported). Modules imported already stay as they are."""
    m = importlib.machinery
    sys.path_hooks.insert(
        0,
        m.FileFinder.path_hook(
            (m.SourceFileLoader, m.SOURCE_SUFFIXES),
            (m.ExtensionFileLoader, m.EXTENSION_SUFFIXES),
            (m.SourcelessFileLoader, m.BYTECODE_SUFFIXES),
        ),
    )
    sys.path_importer_cache.clear()


def source_path(module: str) -> Path:
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def source_hash(module: str) -> str:
    return hashlib.sha256(source_path(module).read_bytes()).hexdigest()


def compiled_modules() -> list[str]:
    """The hot-path modules that import as C extensions here."""
    compiled = []
    for module in HOT_PATH:
        spec = importlib.util.find_spec(module)
        if spec is not None and isinstance(spec.loader, importlib.machinery.ExtensionFileLoader):
            compiled.append(module)
    return compiled


def describe() -> str:
    """One line for benchmarks: how much of the hot path runs compiled."""
    n = len(compiled_modules())
    if n == 0:
        return "hot path interpreted (tools/build_native.py compiles it)"
    return f"hot path compiled with mypyc ({n} of {len(HOT_PATH)} modules)"


def stale_modules(compiled: list[str], built: dict[str, str]) -> list[str]:
    """The compiled modules whose source is not what the build (its manifest) compiled."""
    return [m for m in compiled if built.get(m) != source_hash(m)]


def read_manifest() -> dict[str, str]:
    try:
        built = json.loads(MANIFEST.read_text())
    except (OSError, ValueError):
        return {}  # no build recorded: every compiled module counts as stale
    return built if isinstance(built, dict) else {}


@functools.cache
def check_fresh() -> None:
    """Raise StaleBuildError if a compiled module's source changed after it was built."""
    compiled = compiled_modules()
    if not compiled:
        return
    stale = stale_modules(compiled, read_manifest())
    if stale:
        names = ", ".join(str(source_path(m).relative_to(ROOT)) for m in stale)
        raise StaleBuildError(
            f"compiled modules are older than their source ({names}): rebuild them with "
            "`python tools/build_native.py`, or run interpreted after "
            "`python tools/build_native.py --clean`"
        )
