"""Typed, frozen configuration of go2-safety, loaded from YAML.

Usage::

    cfg = load_config("configs/sim.yaml")
    cfg.controller.alpha

Unknown keys and bad values raise :class:`go2_safety.errors.ConfigError` naming the field.
Each section lives in its own module; see ``configs/sim.yaml`` for every key with its unit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, ValidationError

from go2_safety.config._base import Section, format_validation_error
from go2_safety.config.arena import ArenaConfig, FootprintConfig
from go2_safety.config.bridge import BridgeConfig, EStopConfig, TlsConfig
from go2_safety.config.camera import CameraConfig, FloorPoint
from go2_safety.config.controller import ControllerConfig
from go2_safety.config.perception import PerceptionConfig
from go2_safety.config.poisson import PoissonConfig
from go2_safety.config.recording import RecordingConfig
from go2_safety.errors import ConfigError

__all__ = [
    "ArenaConfig", "BridgeConfig", "CameraConfig", "Config", "ControllerConfig", "EStopConfig",
    "FloorPoint", "FootprintConfig", "PerceptionConfig", "PoissonConfig", "RecordingConfig",
    "TlsConfig", "config_from_dict", "load_config",
]


class Config(Section):
    """The whole configuration. Every section has defaults; a YAML file overrides some."""

    name: str = Field("unnamed", description="a label for logs and recordings")
    arena: ArenaConfig = Field(default_factory=ArenaConfig)
    footprint: FootprintConfig = Field(default_factory=FootprintConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    perception: PerceptionConfig = Field(default_factory=PerceptionConfig)
    poisson: PoissonConfig = Field(default_factory=PoissonConfig)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    bridge: BridgeConfig = Field(default_factory=BridgeConfig)
    recording: RecordingConfig = Field(default_factory=RecordingConfig)


def config_from_dict(data: dict[str, Any] | None, source: str = "config") -> Config:
    """Validate a mapping (as read from YAML) into a frozen :class:`Config`."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of sections, got {type(data).__name__}")
    try:
        return Config.model_validate(data)
    except ValidationError as err:
        raise format_validation_error(err, source) from None


def load_config(path: str | Path) -> Config:
    """Read and validate a YAML config file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such config file")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise ConfigError(f"{p}: not valid YAML: {err}") from None
    return config_from_dict(data, str(p))
