"""A run's settings: the typed schema (frozen dataclasses with ranges and units) and reading
YAML plus `--set` overrides into it, validated once at the edge."""

from rtctl.config.loading import config_to_yaml, load_config, parse_override
from rtctl.config.settings import (
    AmplifierConfig,
    CanConfig,
    ControllerConfig,
    EncoderConfig,
    FaultsConfig,
    FrictionConfig,
    FrictionParams,
    GmsParams,
    LogConfig,
    ObserverConfig,
    PlantConfig,
    RealtimeConfig,
    ReferenceConfig,
    RunConfig,
    SafetyConfig,
    SimConfig,
    SimEncoderConfig,
    Srv02Params,
)

__all__ = [
    "AmplifierConfig",
    "CanConfig",
    "ControllerConfig",
    "EncoderConfig",
    "FaultsConfig",
    "FrictionConfig",
    "FrictionParams",
    "GmsParams",
    "LogConfig",
    "ObserverConfig",
    "PlantConfig",
    "RealtimeConfig",
    "ReferenceConfig",
    "RunConfig",
    "SafetyConfig",
    "SimConfig",
    "SimEncoderConfig",
    "Srv02Params",
    "config_to_yaml",
    "load_config",
    "parse_override",
]
