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

from pydantic import Field, model_validator

from go2_safety.config._base import Section, read_yaml, validate_mapping
from go2_safety.config.arena import ArenaConfig, FootprintConfig
from go2_safety.config.bridge import BridgeConfig, EStopConfig, TlsConfig
from go2_safety.config.camera import CameraConfig, FloorPoint
from go2_safety.config.controller import ControllerConfig
from go2_safety.config.latency import LatencyConfig
from go2_safety.config.liveview import LiveViewConfig
from go2_safety.config.perception import PerceptionConfig
from go2_safety.config.poisson import PoissonConfig
from go2_safety.config.pose import PoseConfig
from go2_safety.config.recording import RecordingConfig

__all__ = [
    "ArenaConfig", "BridgeConfig", "CameraConfig", "Config", "ControllerConfig", "EStopConfig",
    "FloorPoint", "FootprintConfig", "LatencyConfig", "LiveViewConfig", "PerceptionConfig", "PoissonConfig", "PoseConfig",
    "RecordingConfig",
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
    latency: LatencyConfig = Field(default_factory=LatencyConfig)
    pose: PoseConfig = Field(default_factory=PoseConfig)
    liveview: LiveViewConfig = Field(default_factory=LiveViewConfig)

    @model_validator(mode="after")
    def _check(self) -> "Config":
        fp = self.footprint
        span = fp.margin * max(fp.length, fp.width)
        if span > min(self.arena.size):
            raise ValueError(f"footprint: margin * max(length, width) = {span:.3f} m exceeds the arena "
                             f"({self.arena.size[0]} x {self.arena.size[1]} m): the robot would not fit (units: metres)")
        return self


def config_from_dict(data: dict[str, Any] | None, source: str = "config") -> Config:
    """Validate a mapping (as read from YAML) into a frozen :class:`Config`."""
    return validate_mapping(Config, data, source, "configuration (sections at the top level)")


def load_config(path: str | Path) -> Config:
    """Read and validate a YAML config file."""
    return config_from_dict(read_yaml(path, "config"), str(path))
