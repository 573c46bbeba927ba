"""CiA 402 dictionaries: an EDS or DCF read into canopen's object dictionary, once per file, and
rtctl's own EDS for its simulated drive (the standard objects only)."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from rtctl.config.shipped import config_dir
from rtctl.errors import ProtocolError


def default_eds() -> Path:
    """rtctl's own dictionary for its simulated drive: the standard objects only."""
    return config_dir() / "cia402" / "rtctl-sim-drive.eds"


def load_dictionary(path: str | Path | None, node_id: int | None) -> tuple[Any, int]:
    """The object dictionary of an EDS or DCF (canopen's), and the node id to use: the one
    given, or the DCF's own. ProtocolError, one line, for a file that cannot be read or a node
    id nobody names. Parsed once per file, node id and version of the file in a process
    (the driver and the simulated drive of a run share it; neither changes it)."""
    source = Path(path) if path is not None else default_eds()
    try:
        stamp = source.stat().st_mtime_ns
    except OSError as exc:
        raise ProtocolError(f"cannot read the dictionary {source}: {exc.strerror}") from None
    return _load(str(source), node_id, stamp)


@functools.lru_cache(maxsize=16)
def _load(source: str, node_id: int | None, stamp: int) -> tuple[Any, int]:
    import canopen  # late: only bring-up and the simulated drive read dictionaries

    try:
        od = canopen.import_od(source, node_id)
    except Exception as exc:  # configparser's, canopen's and the OS's own errors
        raise ProtocolError(f"cannot read the dictionary {source}: {exc}") from None
    found = node_id if node_id is not None else od.node_id
    if not isinstance(found, int) or not 1 <= found <= 127:
        raise ProtocolError(
            f"{source}: no node id (an EDS names none: set cia402.node_id, or give a DCF)"
        )
    return od, found
