"""Reading a run's config: YAML with the safe loader, `--set KEY=VALUE` overrides on top, and
one validation pass before anything moves."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import yaml

from rtctl.config.changes import plan_schedule
from rtctl.config.schema import from_mapping, merge, set_dotted, to_plain
from rtctl.config.settings import RunConfig
from rtctl.errors import ConfigError, ConfigFileError


def parse_override(text: str) -> tuple[str, Any]:
    """`a.b=VALUE` into the key and the YAML value (so 0.5 is a number and true a bool)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError("--set", "KEY=VALUE", text)
    try:
        parsed = yaml.safe_load(value) if value.strip() else ""
    except yaml.YAMLError:
        parsed = value
    return key.strip(), parsed


def load_config(
    path: str | Path | list[str | Path] | tuple[str | Path, ...] | None = None,
    overrides: list[str] | tuple[str, ...] = (),
) -> RunConfig:
    """Read `path` (or the defaults; a list of files is layered in order, later keys win),
    apply `KEY=VALUE` overrides, and validate everything once, merged."""
    paths = [] if path is None else list(path) if isinstance(path, (list, tuple)) else [path]
    raw: dict[str, Any] = {}
    for one in paths:
        raw = merge(raw, _read(one))
    for item in overrides:
        key, value = parse_override(item)
        set_dotted(raw, key, value)
    return build_config(raw)


def load_config_values(paths: list[Path] | tuple[Path, ...], values: dict[str, Any]) -> RunConfig:
    """The files layered, then dotted keys set to values already parsed (a sweep's grid
    points), validated once."""
    raw: dict[str, Any] = {}
    for one in paths:
        raw = merge(raw, _read(one))
    for key, value in values.items():
        set_dotted(raw, key, value)
    return build_config(raw)


def build_config(raw: dict[str, Any]) -> RunConfig:
    """A run's config from a plain mapping, validated: the schema, then the schedule, each set
    planned as it would be applied (its keys tunable online, its values valid)."""
    config = from_mapping(RunConfig, raw)
    plan_schedule(config)
    return config


def read_yaml(path: str | Path, who: str) -> Any:
    """A YAML file's contents; a file that cannot be read or parsed is one line, `who:`
    first (config, sweep, autotune)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigFileError(f"{who}: cannot read {path}: {exc.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigFileError(f"{who}: {path} is not valid YAML{where}") from None


def _read(path: str | Path) -> dict[str, Any]:
    raw = read_yaml(path, "config")
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ConfigError(f"(top level of {path})", "a mapping of keys to values", raw)
    return raw


def config_to_yaml(config: RunConfig) -> str:
    return yaml.safe_dump(to_plain(config), sort_keys=False)


def config_digest(config: RunConfig) -> str:
    """sha256 of the config as YAML: the same settings, the same digest."""
    return hashlib.sha256(config_to_yaml(config).encode()).hexdigest()
