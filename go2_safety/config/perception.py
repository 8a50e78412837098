"""Segmentation, occupancy and velocity estimation settings."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from go2_safety.config._base import PositiveFloat, Section, Vec2


class PerceptionConfig(Section):
    segmenter: Literal["prompt", "background", "cnn"] = Field("prompt", description="segmentation method")
    positive_prompts: tuple[Vec2, ...] = Field((), description="pixels on the obstacle (u, v) [px]")
    negative_prompts: tuple[Vec2, ...] = Field((), description="pixels off the obstacle (u, v) [px]")
    prompt_image: str = Field("", description="image the prompts were clicked on (empty: first frame)")
    background_image: str = Field("", description="empty-arena image for background subtraction")
    cnn_weights: str = Field("data/models/segnet.pt", description="weights of the CNN segmenter")
    min_area_px: int = Field(30, ge=1, description="smallest blob kept as an obstacle [px^2]")
    flow_lowpass_s: PositiveFloat = Field(0.05, description="velocity low-pass time constant [s]")
    max_obstacles: int = Field(4, ge=1, le=32, description="dynamic layers tracked at most [-]")
