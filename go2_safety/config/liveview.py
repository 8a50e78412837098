"""Foxglove live view settings (``--foxglove``; :mod:`go2_safety.liveview`)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from go2_safety.config._base import PositiveFloat, Section


class LiveViewConfig(Section):
    queue_size: int = Field(256, ge=1, le=100_000,
                            description="hand-offs (messages or frames) held between the loop and the publisher "
                                        "thread; when full the oldest is dropped and counted [-]")
    client_backlog: int = Field(256, ge=1, le=100_000,
                                description="messages the server holds per client before dropping the oldest [-]")
    publish_period_s: float = Field(0.03, ge=0.0, le=1.0,
                                    description="the publisher thread is woken at most this often; the frames "
                                                "in between go out together (each wake-up of the publisher and of "
                                                "the server's threads costs ~0.1 ms CPU on a loaded machine; the "
                                                "view shows a frame up to this much later) [s]")
    build_without_file: Literal["loop", "publisher"] = Field(
        "loop", description="with no MCAP file (--no-record), where a subscribed channel's messages are built: "
                            "'loop' (on the control loop's thread, after the command) or 'publisher' (on the live "
                            "view's thread, from references the loop hands over; it holds the GIL ~1.3 ms per frame "
                            "while the loop runs, which measured worse for frame -> command)")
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
