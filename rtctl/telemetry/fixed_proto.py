"""Flat numeric records as protobuf messages of one fixed layout.

The three cycle topics (/control, /timing, /sim/plant) are half a run's messages and nearly
all of its bytes. Written as protobuf (proto2, every field optional and always present, in
field-number order: doubles and sfixed64 as 8 bytes, bools as 1) every message of a topic is
the same bytes in the same places, so a reader views a chunk's payloads as a numpy structured
array instead of parsing text, and any protobuf reader (Foxglove, `mcap cat`, protobuf's own
runtime) still decodes them from the FileDescriptorSet the channel's schema carries. protobuf's
runtime is not needed to write or read them: the layout is this simple, and the descriptor is
written and read here by hand (the encoding of a handful of nested messages).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# FieldDescriptorProto.Type values and the wire types they travel as
_DOUBLE, _SFIXED64, _BOOL = 1, 16, 8
_FIXED64_WIRE, _VARINT_WIRE = 1, 0
_KINDS: dict[type, tuple[int, int, str]] = {
    float: (_DOUBLE, _FIXED64_WIRE, "<f8"),
    int: (_SFIXED64, _FIXED64_WIRE, "<i8"),
    bool: (_BOOL, _VARINT_WIRE, "u1"),
}
_BY_TYPE = {proto_type: kind for kind, (proto_type, _, _) in _KINDS.items()}
_LABEL_OPTIONAL = 1


class LayoutError(ValueError):
    """Payloads or a descriptor that are not of the fixed layout."""


@dataclass(frozen=True)
class FixedMessage:
    """A message `package.Name` of flat fields (name, float | int | bool), numbered from 1."""

    full_name: str
    fields: tuple[tuple[str, type], ...]
    dtype: np.dtype[Any] = field(init=False, compare=False)
    _tags: np.ndarray[Any, Any] = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if "." not in self.full_name:
            raise ValueError(f"{self.full_name!r}: a message name needs its package")
        if not 0 < len(self.fields) <= 15:  # a one-byte tag holds field numbers up to 15
            raise ValueError(f"{self.full_name}: 1 to 15 fields, not {len(self.fields)}")
        items: list[tuple[str, str]] = []
        tags = []
        for number, (name, kind) in enumerate(self.fields, start=1):
            _, wire, dtype = _KINDS[kind]
            items += [(f"_tag{number}", "u1"), (name, dtype)]
            tags.append((number << 3) | wire)
        object.__setattr__(self, "dtype", np.dtype(items))  # packed: no alignment padding
        object.__setattr__(self, "_tags", np.array(tags, dtype=np.uint8))

    @property
    def size(self) -> int:
        """Bytes of one message."""
        return int(self.dtype.itemsize)

    def encode_rows(self, columns: list[Any]) -> bytes:
        """Messages of equal-length value columns (one per field, in field order), back to
        back: message i is bytes [i * size, (i + 1) * size)."""
        n = len(columns[0]) if columns else 0
        out = np.empty(n, dtype=self.dtype)
        for number, ((name, kind), values) in enumerate(
            zip(self.fields, columns, strict=True), start=1
        ):
            out[f"_tag{number}"] = self._tags[number - 1]
            out[name] = np.asarray(values) != 0 if kind is bool else values
        return out.tobytes()

    def view(self, data: bytes | memoryview) -> np.ndarray[Any, Any]:
        """Payloads back to back as a structured array, each message's tags checked."""
        if len(data) % self.size:
            raise LayoutError(
                f"{self.full_name}: {len(data)} bytes are not whole {self.size}-byte messages"
            )
        rows = np.frombuffer(data, dtype=self.dtype)
        for number in range(1, len(self.fields) + 1):
            if rows.size and not np.all(rows[f"_tag{number}"] == self._tags[number - 1]):
                raise LayoutError(f"{self.full_name}: field {number}'s tag is not where it belongs")
        return rows

    def columns(self, data: bytes | memoryview, names: tuple[str, ...]) -> dict[str, Any]:
        """The named fields of messages back to back, as float arrays (bools as 0/1)."""
        rows = self.view(data)
        missing = [n for n in names if n not in rows.dtype.names]
        if missing:
            raise LayoutError(f"{self.full_name} has no field {missing[0]!r}")
        return {name: rows[name].astype(float) for name in names}

    def dicts(self, data: bytes | memoryview) -> list[dict[str, Any]]:
        """Messages as mappings with Python values of each field's kind."""
        rows = self.view(data)
        names = [name for name, _ in self.fields]
        lists = [rows[name].tolist() for name in names]
        kinds = [kind for _, kind in self.fields]
        return [
            {name: kind(value) for name, kind, value in zip(names, kinds, values, strict=True)}
            for values in zip(*lists, strict=True)
        ]

    def descriptor_set(self) -> bytes:
        """The FileDescriptorSet an MCAP protobuf schema carries for this message."""
        package, name = self.full_name.rsplit(".", 1)
        fields = b"".join(
            _message(
                2,  # DescriptorProto.field
                _string(1, field_name)
                + _varint_field(3, number)
                + _varint_field(4, _LABEL_OPTIONAL)
                + _varint_field(5, _KINDS[kind][0]),
            )
            for number, (field_name, kind) in enumerate(self.fields, start=1)
        )
        descriptor = _message(4, _string(1, name) + fields)  # FileDescriptorProto.message_type
        file = _string(1, f"{self.full_name}.proto") + _string(2, package) + descriptor
        return _message(1, file + _string(12, "proto2"))  # FileDescriptorSet.file

    @classmethod
    def from_descriptor_set(cls, data: bytes, full_name: str) -> FixedMessage:
        """The message `full_name` from a FileDescriptorSet, if it is of the fixed layout:
        numbered 1..n in order, each a double, sfixed64 or bool."""
        package, name = full_name.rsplit(".", 1)
        for file in _fields(data, 1):
            if _first(file, 2, b"").decode() != package:
                continue
            for message in _fields(file, 4):
                if _first(message, 1, b"").decode() != name:
                    continue
                found = []
                for number, spec in enumerate(_fields(message, 2), start=1):
                    proto_type = _first_varint(spec, 5)
                    if _first_varint(spec, 3) != number or proto_type not in _BY_TYPE:
                        raise LayoutError(f"{full_name}: not of the fixed layout")
                    found.append((_first(spec, 1, b"").decode(), _BY_TYPE[proto_type]))
                return cls(full_name, tuple(found))
        raise LayoutError(f"the schema has no message {full_name}")


# -- the protobuf wire format, as far as descriptors need it ----------------------------------


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _varint_field(number: int, value: int) -> bytes:
    return _varint(number << 3) + _varint(value)


def _message(number: int, body: bytes) -> bytes:
    return _varint((number << 3) | 2) + _varint(len(body)) + body


def _string(number: int, text: str) -> bytes:
    return _message(number, text.encode())


def _read_varint(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if at >= len(data):
            raise LayoutError("a descriptor cut short")
        byte = data[at]
        value |= (byte & 0x7F) << shift
        at, shift = at + 1, shift + 7
        if not byte & 0x80:
            return value, at


def _entries(data: bytes) -> list[tuple[int, int | bytes]]:
    """(field number, value) of one message: varints as ints, length-delimited as bytes."""
    out: list[tuple[int, int | bytes]] = []
    at = 0
    while at < len(data):
        key, at = _read_varint(data, at)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, at = _read_varint(data, at)
            out.append((number, value))
        elif wire == 2:
            length, at = _read_varint(data, at)
            out.append((number, data[at : at + length]))
            at += length
        elif wire in (1, 5):
            at += 8 if wire == 1 else 4
        else:
            raise LayoutError(f"wire type {wire} in a descriptor")
    return out


def _fields(data: bytes, number: int) -> list[bytes]:
    return [v for n, v in _entries(data) if n == number and isinstance(v, bytes)]


def _first(data: bytes, number: int, default: bytes) -> bytes:
    found = _fields(data, number)
    return found[0] if found else default


def _first_varint(data: bytes, number: int) -> int:
    for n, value in _entries(data):
        if n == number and isinstance(value, int):
            return value
    return -1
