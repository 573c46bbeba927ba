"""Turn plain mappings (parsed YAML) into frozen, typed dataclasses, checking every field once.

Written by hand rather than with a validation library because the rules are few (numbers with
ranges, literals, nested sections) and the error has to be one line naming the dotted key, what
was expected and what was found, with a "did you mean" for near-miss keys.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from rtctl.errors import ConfigError, UnknownKeyError

T = TypeVar("T")


def setting(
    default: Any,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    unit: str = "",
) -> Any:
    """A dataclass field with a range and a unit that `from_mapping` checks."""
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "unit": unit}
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        value = default
        return dataclasses.field(default_factory=lambda: value, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str:
    parts = []
    for name, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(name) is not None:
            parts.append(f"{sym} {meta[name]:g}")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    return (" " + " and ".join(parts) if parts else "") + unit


def _check_range(key: str, value: float, meta: Mapping[str, Any], kind: str) -> None:
    bad = (
        (meta.get("gt") is not None and not value > meta["gt"])
        or (meta.get("ge") is not None and not value >= meta["ge"])
        or (meta.get("lt") is not None and not value < meta["lt"])
        or (meta.get("le") is not None and not value <= meta["le"])
    )
    if bad:
        raise ConfigError(key, f"{kind}{_range_text(meta)}", value)


def _convert(key: str, tp: Any, raw: Any, meta: Mapping[str, Any]) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        options = get_args(tp)
        if raw is None and type(None) in options:
            return None
        non_none = [o for o in options if o is not type(None)]
        if len(non_none) == 1:
            return _convert(key, non_none[0], raw, meta)
        raise TypeError(f"unsupported union at {key}")  # a schema bug, not a user error
    if origin is Literal:
        choices = get_args(tp)
        if raw not in choices:
            names = " | ".join(str(c) for c in choices)
            raise ConfigError(key, f"one of {names}", raw)
        return raw
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return from_mapping(tp, raw, key)
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(raw, (list, tuple)):
            raise ConfigError(key, "a list", raw)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(f"{key}[{i}]", args[0], v, meta) for i, v in enumerate(raw))
        raise TypeError(f"unsupported tuple at {key}")
    if origin is dict:
        # A free-form section (a user's controller parameters): plain YAML values, string keys.
        if not isinstance(raw, Mapping) or not all(isinstance(k, str) for k in raw):
            raise ConfigError(key, "a mapping of names to values", raw)
        return dict(raw)
    if tp is bool:
        if not isinstance(raw, bool):
            raise ConfigError(key, "true or false", raw)
        return raw
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ConfigError(key, f"an integer{_range_text(meta)}", raw)
        _check_range(key, raw, meta, "an integer")
        return raw
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise ConfigError(key, f"a number{_range_text(meta)}", raw)
        value = float(raw)
        if not math.isfinite(value):
            raise ConfigError(key, "a finite number", raw)
        _check_range(key, value, meta, "a number")
        return value
    if tp is str:
        if not isinstance(raw, str):
            raise ConfigError(key, "a string", raw)
        return raw
    raise TypeError(f"unsupported type {tp!r} at {key}")


@functools.cache
def _shape(cls: type[Any]) -> tuple[dict[str, Any], dict[str, dataclasses.Field[Any]]]:
    """A dataclass's resolved field types and its fields, looked up once: resolving the hints
    is most of the cost of building a section, and live changes build sections in the run."""
    return get_type_hints(cls), {f.name: f for f in dataclasses.fields(cls) if f.init}


def from_mapping(cls: type[T], raw: Any, path: str = "") -> T:
    """Build `cls` from `raw`, filling defaults; raise ConfigError on the first bad field."""
    where = path or "(top level)"
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise ConfigError(where, "a mapping of keys to values", raw)
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    prepare = getattr(cls, "prepare_raw", None)
    if callable(prepare):
        raw = prepare(raw)  # a section whose defaults come from another (sim.plant)
    hints, fields = _shape(cls)
    for name in raw:
        if not isinstance(name, str) or name not in fields:
            close = difflib.get_close_matches(str(name), list(fields), n=1, cutoff=0.6)
            prefix = f"{path}." if path else ""
            raise UnknownKeyError(
                f"{prefix}{name}", list(fields), f"{prefix}{close[0]}" if close else None
            )
    values: dict[str, Any] = {}
    for name, fld in fields.items():
        key = f"{path}.{name}" if path else name
        if name in raw:
            values[name] = _convert(key, hints[name], raw[name], fld.metadata)
        elif dataclasses.is_dataclass(hints[name]):
            values[name] = from_mapping(hints[name], {}, key)
    obj = cls(**values)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        validate(path)  # cross-field rules (e.g. fc <= fs) that no single field can state
    return typing.cast(T, obj)


def to_plain(obj: Any) -> Any:
    """The inverse of `from_mapping`: dataclasses to dicts and tuples to lists, for YAML."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    return obj


def merge(base: Mapping[str, Any], layer: Mapping[str, Any]) -> dict[str, Any]:
    """`layer` over `base`: sections merge key by key, anything else in `layer` wins."""
    out = dict(base)
    for key, value in layer.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def set_dotted(tree: dict[str, Any], dotted: str, value: Any) -> None:
    """Put `value` at `a.b.c` in a nested dict, creating sections on the way."""
    parts = dotted.split(".")
    if not all(parts):
        raise ConfigError(dotted, "a dotted key such as sim.plant.inertia", dotted)
    node = tree
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        elif not isinstance(child, dict):
            raise ConfigError(".".join(parts[: i + 1]), "a section", child)
        node = child
    node[parts[-1]] = value


def replace_dotted(section: Any, dotted: str, raw: Any, path: str) -> Any:
    """`section` (a dataclass at `path`) with the value at `dotted` below it replaced by `raw`,
    converted and range-checked as `from_mapping` would, and the `validate` of every dataclass
    on the way run again. Rebuilds only the path it walks: a live change costs microseconds,
    not a whole config."""
    cls: type = type(section)
    hints, fields = _shape(cls)
    name, _, rest = dotted.partition(".")
    key = f"{path}.{name}" if path else name
    if name not in fields:
        close = difflib.get_close_matches(name, list(fields), n=1, cutoff=0.6)
        prefix = f"{path}." if path else ""
        raise UnknownKeyError(key, list(fields), f"{prefix}{close[0]}" if close else None)
    if not rest:
        value = _convert(key, hints[name], raw, fields[name].metadata)
    else:
        child = getattr(section, name)
        if dataclasses.is_dataclass(child) and not isinstance(child, type):
            value = replace_dotted(child, rest, raw, key)
        elif isinstance(child, dict):
            value = dict(child)  # a free-form section: plain values, as YAML gives them
            set_dotted(value, rest, raw)
        else:
            raise ConfigError(key, "a section", child)
    new = dataclasses.replace(section, **{name: value})
    validate = getattr(new, "validate", None)
    if callable(validate):
        validate(path)
    return new


def get_dotted(section: Any, dotted: str) -> Any:
    """The plain value (as YAML would hold it) at `dotted` below a dataclass or mapping."""
    node = section
    for part in dotted.split("."):
        node = node.get(part) if isinstance(node, Mapping) else getattr(node, part, None)
    return to_plain(node)
