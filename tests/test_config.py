"""Config: the shipped files, defaults, overrides, and clear one-line errors for bad input."""

from __future__ import annotations

import re
import string
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from rtctl.app import preflight
from rtctl.app.run import execute
from rtctl.config import RunConfig, config_to_yaml, load_config, parse_override
from rtctl.config.schema import from_mapping
from rtctl.config.shipped import config_dir
from rtctl.errors import ConfigError, ConfigFileError, UnknownKeyError

CONFIG = config_dir()


def test_sim_yaml_is_the_embedded_default() -> None:
    assert load_config(CONFIG / "sim.yaml") == load_config(None) == RunConfig()


def test_sim_yaml_names_every_key() -> None:
    def keys(tree: object, prefix: str = "") -> set[str]:
        if not isinstance(tree, dict):
            return {prefix}
        return set().union(*(keys(v, f"{prefix}.{k}" if prefix else k) for k, v in tree.items()))

    written = yaml.safe_load((CONFIG / "sim.yaml").read_text())
    assert keys(written) == keys(yaml.safe_load(config_to_yaml(RunConfig())))


@pytest.mark.parametrize("name", ["pi-nofriction", "pi-friction", "pi-lugre", "pi-gms"])
def test_paper_rows_load(name: str) -> None:
    cfg = load_config(CONFIG / "paper" / f"{name}.yaml")
    assert cfg.duration_s == 500.0 and cfg.clock == "lockstep"
    expected = {
        "pi-nofriction": ("none", "none"),
        "pi-friction": ("none", "lugre"),
        "pi-lugre": ("lugre", "lugre"),
        "pi-gms": ("gms", "gms"),
    }[name]
    assert (cfg.observer.kind, cfg.sim.friction.kind) == expected


def test_rig_yaml_is_socketcan_realtime_on_the_srv02() -> None:
    cfg = load_config(CONFIG / "rig.yaml")
    assert (cfg.backend, cfg.clock, cfg.can.interface, cfg.can.channel, cfg.can.bitrate) == (
        "can",
        "realtime",
        "socketcan",
        "can0",
        1_000_000,
    )
    assert cfg.plant.kind == "srv02" and cfg.sim.plant is None
    assert cfg.simulated_plant.kind == "srv02"  # simulated, the rig is its own model


def test_overrides_take_dotted_keys_and_yaml_values() -> None:
    cfg = load_config(
        None,
        [
            "sim.plant.inertia=2",
            "observer.kind=gms",
            "clock=realtime",
            "reference.seed=9",
            "log.can_frames=false",
            "observer.model.gms.fractions=[0.5, 0.5]",
            "observer.model.gms.elements=2",
        ],
    )
    assert cfg.sim.plant is not None and cfg.sim.plant.inertia == 2.0
    assert cfg.plant.inertia == 0.63  # the controller's model is its own section
    assert cfg.observer.kind == "gms" and cfg.clock == "realtime"
    assert cfg.reference.seed == 9 and cfg.log.can_frames is False
    assert cfg.observer.model.gms.alphas() == (0.5, 0.5)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("sim.plant.inerta=1", "sim.plant.inerta: unknown key (did you mean sim.plant.inertia?)"),
        ("observer.kind=foo", "observer.kind: expected one of none | lugre | gms, found 'foo'"),
        ("duration_s=-1", "duration_s: expected a number > 0 s, found -1.0"),
        ("rate_hz=fast", "rate_hz: expected a number >= 10 and <= 10000 Hz, found 'fast'"),
        ("reference.seed=1.5", "reference.seed: expected an integer >= 0, found 1.5"),
        ("sim.friction.fc=1", "sim.friction.fc: expected at most fs = 0.33, found 1.0"),
        (
            "sim.friction.fs_negative=0.2",
            "sim.friction.fc: expected at most fs_negative = 0.2, found 0.28",
        ),
        ("sim.friction.drift_share=-1", "sim.friction.drift_share: expected a number > -1"),
        ("sim.plant=3", "sim.plant: expected a mapping of keys to values, found 3"),
        ("log.can_frames=yes please", "log.can_frames: expected true or false"),
        (
            "sim.friction.gms.fractions=[0.5, 0.6, 0.1, 0.1]",
            "sim.friction.gms.fractions: expected positive fractions summing to 1",
        ),
        ("sim.substeps=0", "sim.substeps: expected an integer >= 1 and <= 1000, found 0"),
        ("duration_s=.nan", "duration_s: expected a finite number"),
        ("identify.fast_dwell_s=0", "identify.fast_dwell_s: expected a number > 0 s, found 0"),
        ("identify.fast_dwell_s=soon", "identify.fast_dwell_s: expected a number > 0 s"),
        ("nosuchkey", "--set: expected KEY=VALUE, found 'nosuchkey'"),
    ],
)
def test_bad_values_name_the_key_and_what_was_expected(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(None, [override])
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_a_rate_the_bus_cannot_carry_is_refused_before_anything_moves() -> None:
    """The schema knows no protocol: the bus-load check is made above it, by every command
    and by `execute`, before anything is opened."""
    config = load_config(None, ["rate_hz=5000"])
    message = "rate_hz: expected a rate whose worst-case bus load is within can.max_bus_load = 1"
    with pytest.raises(ConfigError) as err:
        preflight.check(config)
    assert message in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=r"within can\.max_bus_load"):
        execute(config, None, record=False)
    assert preflight.check(load_config(None, ["rate_hz=2000"])).rate_hz == 2000.0


def test_unknown_key_lists_the_known_ones() -> None:
    with pytest.raises(UnknownKeyError) as err:
        load_config(None, ["controler.kp=1"])
    assert "did you mean controller?" in str(err.value)


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigFileError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration_s: [1,\n")
    with pytest.raises(ConfigFileError, match="not valid YAML at line"):
        load_config(bad)
    listed = tmp_path / "list.yaml"
    listed.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_config(listed)


def test_yaml_cannot_run_code(tmp_path: Path) -> None:
    evil = tmp_path / "evil.yaml"
    evil.write_text("duration_s: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(ConfigFileError):
        load_config(evil)


def test_the_simulated_plant_is_the_model_unless_sim_plant_says_what_differs() -> None:
    model_only = load_config(None, ["plant.kind=srv02", "plant.srv02.gear=50"])
    assert model_only.sim.plant is None and model_only.simulated_plant == model_only.plant
    differing = load_config(None, ["plant.kind=srv02", "sim.plant.srv02.ra=3.0"])
    true = differing.simulated_plant
    assert (true.kind, true.srv02.ra, true.srv02.gear) == ("srv02", 3.0, 70.0)
    assert differing.plant.srv02.ra == 2.6
    with pytest.raises(ConfigError, match=r"sim\.plant\.inertia: expected a number > 0"):
        load_config(None, ["sim.plant.inertia=0"])


def test_round_trip_through_yaml() -> None:
    cfg = load_config(None, ["observer.kind=gms", "sim.plant.kind=srv02"])
    assert cfg.sim.plant is not None
    assert from_mapping(RunConfig, yaml.safe_load(config_to_yaml(cfg))) == cfg


def test_parse_override_keeps_strings_that_are_not_yaml() -> None:
    assert parse_override("can.channel=vcan0") == ("can.channel", "vcan0")
    assert parse_override("log.out=") == ("log.out", "")


KEYS = [
    "duration_s",
    "rate_hz",
    "clock",
    "reference.kind",
    "reference.seed",
    "observer.gain",
    "sim.friction.kind",
    "sim.plant.inertia",
    "sim.friction.gms",
    "controller",
    "can.bitrate",
    "encoder.counts_per_rev",
    "log.out",
    "bogus.key",
    "sim.friction.gms.fractions",
    "sim.substeps",
]
VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**9), 10**9),
    st.floats(allow_nan=True),
    st.text(string.printable, max_size=8),
    st.lists(st.floats(-2, 2), max_size=5),
    st.dictionaries(st.sampled_from(["kind", "x", "elements"]), st.integers(-3, 3), max_size=2),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(KEYS), VALUES), max_size=4))
def test_malformed_input_is_a_config_error_or_a_valid_config(
    edits: list[tuple[str, object]],
) -> None:
    raw: dict[str, object] = {}
    for key, value in edits:
        node = raw
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                break
            node = child
        else:
            node[parts[-1]] = value
    try:
        cfg = from_mapping(RunConfig, raw)
    except ConfigError as exc:
        assert str(exc).startswith("config: ") and "\n" not in str(exc)
    else:
        assert cfg.duration_s > 0 and cfg.rate_hz >= 10


def test_config_files_layer_in_order_section_by_section(tmp_path: Path) -> None:
    from rtctl.app.run import execute
    from rtctl.telemetry.mcap_format import read_config

    first = tmp_path / "first.yaml"
    second = tmp_path / "second.yaml"
    first.write_text("duration_s: 0.5\nobserver: {kind: gms, gain: 0.5}\ncontroller: {kp: 3.0}\n")
    second.write_text("observer: {gain: 0.75}\ncontroller: {ki: 9.0}\n")
    config = load_config([first, second], ["controller.kp=5.0"])
    assert (config.observer.kind, config.observer.gain) == ("gms", 0.75)  # merged, later wins
    assert (config.controller.kp, config.controller.ki) == (5.0, 9.0)  # --set last of all
    with pytest.raises(ConfigError, match=r"\(top level of .*bad.yaml\)"):
        bad = tmp_path / "bad.yaml"
        bad.write_text("- a list\n")
        load_config([first, bad])
    # the file a run writes holds the merged config
    execute(config, tmp_path / "layered.mcap")
    assert read_config(tmp_path / "layered.mcap")["observer"]["gain"] == 0.75


def test_what_was_found_is_an_excerpt_not_the_whole_file(tmp_path: Path) -> None:
    """A text file that is not YAML mappings (here 200 lines of one scalar) is named, not
    reprinted: the error stays one line of bounded length."""
    lines = "\n".join(f"user{i}:x:{i}:{i}::/home/user{i}:/bin/sh" for i in range(200))
    not_a_config = tmp_path / "passwd"
    not_a_config.write_text(lines + "\n")
    with pytest.raises(ConfigError) as err:
        load_config(not_a_config)
    message = str(err.value)
    assert "\n" not in message and len(message) < 160 + len(str(not_a_config))
    assert "found 'user0:x:0:0::/home/user0:/bin/sh user1" in message
    assert re.search(r"… \((\d{4,}) characters\)$", message)
