"""A run's settings: the typed schema (frozen dataclasses with ranges and units) and reading
YAML plus `--set` overrides into it, validated once at the edge."""

from rtctl.config.loading import config_to_yaml, load_config, parse_override
from rtctl.config.models import (
    FrictionConfig,
    FrictionParams,
    GmsParams,
    PlantConfig,
    Srv02Params,
)
from rtctl.config.settings import (
    CanConfig,
    CheckConfig,
    ControllerConfig,
    EncoderConfig,
    IdentifyConfig,
    LogConfig,
    ObserverConfig,
    RealtimeConfig,
    ReferenceConfig,
    RunConfig,
    SafetyConfig,
    ScheduledChange,
)
from rtctl.config.sim_settings import (
    AmplifierConfig,
    FaultsConfig,
    SimConfig,
    SimEncoderConfig,
)

__all__ = [
    "AmplifierConfig",
    "CanConfig",
    "CheckConfig",
    "ControllerConfig",
    "EncoderConfig",
    "FaultsConfig",
    "FrictionConfig",
    "FrictionParams",
    "GmsParams",
    "IdentifyConfig",
    "LogConfig",
    "ObserverConfig",
    "PlantConfig",
    "RealtimeConfig",
    "ReferenceConfig",
    "RunConfig",
    "SafetyConfig",
    "ScheduledChange",
    "SimConfig",
    "SimEncoderConfig",
    "Srv02Params",
    "config_to_yaml",
    "load_config",
    "parse_override",
]
