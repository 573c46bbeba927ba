"""Framings of files older rtctl builds wrote, read where the current reader cannot: isolated
here so that each can be dropped with the files it serves.

- Payloads that did not end in a newline: JSON objects back to back, `{..}{..}`.
- /can payloads that did not lead with the frame id (`{"id":...,"dlc":...,`): counted from
  the JSON bytes instead of from their heads.

Files from before the cycle topics were protobuf hold those topics as JSON: they are read as
JSON topics are, by rtctl.telemetry.mcap_columns.
"""

from __future__ import annotations


def delimited(part: bytes) -> bytes:
    """A chunk's payloads as newline-delimited JSON, newline-terminated: as written since
    payloads end in a newline; split at each `}{` for a file from before."""
    return part if part.endswith(b"\n") else part.replace(b"}{", b"}\n{") + b"\n"


def comma_separated(joined: bytes) -> bytes:
    """Concatenated JSON objects whose strings hold no braces, comma-separated for one parse:
    newline-separated as written now, or back to back from before."""
    if joined.endswith(b"\n"):
        return joined.replace(b"}\n{", b"},{")
    return joined.replace(b"}{", b"},{")


def frames_by_id_from_json(
    parts: list[bytes], lengths: dict[int, int]
) -> dict[int, tuple[int, int]]:
    """`mcap_columns.can_frames_by_id` for files from before /can payloads led with the id: counted
    straight from the JSON bytes, one count a protocol id (parsing two million frames would
    dominate the analysis); other ids are counted together under -1, at 8 bytes."""
    frames = {
        fid: (sum(p.count(b'"id":%d,' % fid) for p in parts), _recorded_length(parts, fid, n))
        for fid, n in lengths.items()
    }
    other = sum(p.count(b'"id":') for p in parts) - sum(n for n, _ in frames.values())
    if other:
        frames[-1] = (other, 8)
    return frames


def _recorded_length(parts: list[bytes], fid: int, default: int) -> int:
    """The payload length of the first frame of `fid` in the file (every frame of an id has
    the same in this protocol), or `default` if there is none."""
    key = b'"id":%d,"data":"' % fid
    for p in parts:
        start = p.find(key)
        if start >= 0:
            start += len(key)
            return (p.index(b'"', start) - start) // 2
    return default
