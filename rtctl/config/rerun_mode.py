"""Where a run's Rerun stream goes, as a typed value: `--rerun MODE` or `log.rerun`.

`off`; `spawn` (start a local viewer); `connect[:URL]` (a running viewer, 127.0.0.1 by
default); `save:PATH.rrd` (a recording file); `serve[:PORT]` (a gRPC server bound to 127.0.0.1
that viewers connect to). Parsing is exhaustive: every text is one of these or a ValueError, so
no spelling of a mode can fall through to writing a file.
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
DEFAULT_SERVE_PORT = 9876
MODES_TEXT = "off | spawn | connect[:URL] | save:PATH.rrd | serve[:PORT]"


@dataclass(frozen=True)
class Off:
    pass


@dataclass(frozen=True)
class Spawn:
    pass


@dataclass(frozen=True)
class Connect:
    url: str = DEFAULT_CONNECT_URL


@dataclass(frozen=True)
class Save:
    path: str


@dataclass(frozen=True)
class Serve:
    port: int = DEFAULT_SERVE_PORT


RerunMode = Off | Spawn | Connect | Save | Serve


def parse_rerun_mode(text: str) -> RerunMode:
    """The mode `text` names; ValueError, saying what was expected, for anything else."""
    kind, sep, arg = text.partition(":")
    if kind in ("off", "spawn"):
        if sep:
            raise ValueError(f"{kind} takes no argument, found {text!r}")
        return Off() if kind == "off" else Spawn()
    if kind == "connect":
        return Connect(arg) if arg else Connect()
    if kind == "save":
        if not arg:
            raise ValueError("save needs a path, as in save:run.rrd")
        return Save(arg)
    if kind == "serve":
        if not arg:
            return Serve()
        if not (arg.isdigit() and 0 < int(arg) < 65536):
            raise ValueError(f"serve takes a port number from 1 to 65535, found {arg!r}")
        return Serve(int(arg))
    raise ValueError(f"expected {MODES_TEXT}, found {text!r}")


def mode_text(mode: RerunMode) -> str:
    """The inverse of parse_rerun_mode, for messages and for handing a mode to a process."""
    match mode:
        case Off():
            return "off"
        case Spawn():
            return "spawn"
        case Connect(url):
            return f"connect:{url}"
        case Save(path):
            return f"save:{path}"
        case Serve(port):
            return f"serve:{port}"
