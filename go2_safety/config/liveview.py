"""Foxglove live view settings (``--foxglove``; :mod:`go2_safety.liveview`)."""

from __future__ import annotations

from pydantic import Field, field_validator

from go2_safety.config._base import PositiveFloat, Section


class LiveViewConfig(Section):
    queue_size: int = Field(256, ge=1, le=100_000,
                            description="hand-offs (messages or frames) held between the loop and the publisher "
                                        "thread; when full the oldest is dropped and counted [-]")
    client_backlog: int = Field(256, ge=1, le=100_000,
                                description="messages the server holds per client before dropping the oldest [-]")
    max_rate_hz: dict[str, PositiveFloat] = Field(
        default_factory=lambda: {"foxglove.Grid": 10.0},
        description="per-channel rate limit of the live view [Hz], keyed by topic ('/safety/h') or schema name "
                    "('foxglove.Grid'); a topic key wins over a schema key; channels not named go out at the rate "
                    "they are produced (the camera at its frame rate). The MCAP file is never throttled")

    @field_validator("max_rate_hz")
    @classmethod
    def _keys(cls, v: dict[str, float]) -> dict[str, float]:
        for key in v:
            if not key or key != key.strip():
                raise ValueError(f"max_rate_hz: key {key!r} must be a topic ('/safety/h') or a schema name "
                                 "('foxglove.Grid') without surrounding spaces")
        return v
