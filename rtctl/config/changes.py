"""Changes to a running loop's settings: which keys may change online, and planning a set of
changes against the effective config through the same schema as a config file.

A plan is all or nothing: every key of a set is checked (known, tunable online, a valid
value, a limit only tightened) before any is accepted, so the loop never sees half a set.
The same planning serves live changes (`rtctl tune`) and scheduled ones (`schedule:`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rtctl.config.schema import (
    from_mapping,
    get_dotted,
    replace_dotted,
    set_dotted,
    to_plain,
)
from rtctl.config.settings import RunConfig
from rtctl.errors import ConfigError, Described, UnknownKeyError

# Keys (or whole sections, by prefix) that may change while the loop runs. Everything else
# (rates, the bus, the encoder, the plant) is fixed at start: changing it would need the run
# to start again.
TUNABLE = (
    "controller.kp",
    "controller.ki",
    "controller.params",
    "controller.output_limit",
    "observer.kind",
    "observer.gain",
    "observer.model",
    "reference.value",
    "reference.amplitude",
    "safety.max_velocity",
    "safety.slew_limit",
    "safety.position_window",
)
# Limits may only tighten online: loosening one is a decision for a fresh start.
TIGHTEN_ONLY = ("controller.output_limit", "safety.max_velocity", "safety.slew_limit")
TUNABLE_TEXT = ", ".join(TUNABLE)


@dataclass(frozen=True)
class Change:
    key: str
    old: Any
    new: Any


@dataclass(frozen=True)
class ChangeSet:
    """Changes applied together at one cycle boundary, and the config they leave in effect."""

    changes: tuple[Change, ...]
    config: RunConfig
    source: str  # "tune" (live) or "schedule"

    def sections(self) -> tuple[str, ...]:
        """The top-level sections the set changes, each once, in the order first named."""
        return tuple(dict.fromkeys(c.key.partition(".")[0] for c in self.changes))


def is_tunable(key: str) -> bool:
    return any(key == t or key.startswith(t + ".") for t in TUNABLE)


def _check_tighter(key: str, old: Any, new: Any) -> None:
    if key == "safety.slew_limit":
        if old > 0.0 and not (0.0 < new <= old):
            raise ConfigError(key, f"a slew limit tightened online (0 < limit <= {old:g})", new)
        if old == 0.0 and not new > 0.0:
            raise ConfigError(key, "a slew limit tightened online (> 0; 0 is free)", new)
    elif key == "safety.position_window":
        if old is not None and (new is None or new[0] < old[0] or new[1] > old[1]):
            wanted = f"a window inside [{old[0]:g}, {old[1]:g}] (limits only tighten online)"
            raise ConfigError(key, wanted, new)
    elif key in TIGHTEN_ONLY and new > old:
        raise ConfigError(key, f"at most {old:g} (limits only tighten online)", new)


def plan(
    current: RunConfig,
    assignments: Mapping[str, Any],
    source: str,
    *,
    retunable_params: bool = True,
) -> ChangeSet:
    """The set `assignments` (dotted key to value) would make of `current`; a ConfigError,
    naming the first bad key, if any part of it cannot be applied online.

    Only the sections touched are rebuilt (through the schema, with their own checks): the
    tunable keys live in sections no cross-section rule reads, and a live change is planned
    on the run's own process, where it must cost little.

    `retunable_params`: the running controller accepts new `controller.params` (the built-in
    PI has none; a user's class needs a `retune(params)` method)."""
    if not assignments:
        raise ConfigError("set", "at least one KEY=VALUE", Described("nothing"))
    for key in assignments:
        if not is_tunable(key):
            _refuse_fixed(current, key, assignments[key])
        if key.startswith("controller.params") and not retunable_params:
            raise ConfigError(
                key,
                "a controller that takes new params online (a retune(params) method)",
                Described(f"{current.controller.kind} without one"),
            )
    sections: dict[str, Any] = {}
    changes = []
    for key, value in assignments.items():
        name, _, rest = key.partition(".")
        section = sections.get(name, getattr(current, name))
        old = get_dotted(getattr(current, name), rest)
        section = sections[name] = replace_dotted(section, rest, value, name)
        new = get_dotted(section, rest)
        if key in TIGHTEN_ONLY or key == "safety.position_window":
            _check_tighter(key, old, new)
        changes.append(Change(key, old, new))
    after = dataclasses.replace(current, **sections)
    if after.reference.kind == "filtered-noise":
        for key in ("reference.value", "reference.amplitude"):
            if key in assignments:
                wanted = "a reference kind that uses it (constant, sine, steps)"
                raise ConfigError(key, wanted, Described("reference.kind filtered-noise"))
    return ChangeSet(tuple(changes), after, source)


def _refuse_fixed(current: RunConfig, key: str, value: Any) -> None:
    """A key that is not tunable online: unknown keys get the schema's own error (with its
    "did you mean"), known ones are refused by name whatever the value."""
    probe = to_plain(current)
    probe.pop("schedule", None)
    try:
        set_dotted(probe, key, value)
        from_mapping(RunConfig, probe)
    except UnknownKeyError:
        raise
    except ConfigError:
        pass
    raise ConfigError(key, f"a key tunable online ({TUNABLE_TEXT})", Described("fixed at start"))


def plan_schedule(config: RunConfig) -> list[tuple[float, ChangeSet]]:
    """The config's `schedule:` as change sets in time order, each planned against the config
    the ones before it leave; errors name the entry (`schedule[i].set.KEY`)."""
    planned: list[tuple[float, ChangeSet]] = []
    current = config
    order = sorted(range(len(config.schedule)), key=lambda i: config.schedule[i].t)
    for i in order:
        entry = config.schedule[i]
        if not entry.set:
            raise ConfigError(f"schedule[{i}].set", "at least one key to change", entry.set)
        try:
            changes = plan(current, entry.set, "schedule")
        except ConfigError as exc:
            raise ConfigError(f"schedule[{i}].set.{exc.key}", exc.expected, exc.found) from None
        planned.append((entry.t, changes))
        current = changes.config
    return planned
