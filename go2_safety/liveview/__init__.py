"""Live view of a run in Foxglove: a Foxglove WebSocket server fed by the recorder.

``--foxglove [HOST:PORT]`` on ``run``, ``replay``, ``experiment dodgeball`` and ``sim-go2``
(:func:`add_foxglove_argument`, :func:`open_live_view`) starts a :class:`LiveView`; see
:mod:`go2_safety.liveview.server` for what it streams and why it never slows the loop, and
``configs/foxglove/go2_safety_layout.json`` for the layout (:mod:`go2_safety.liveview.layout`).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator

from go2_safety.config.liveview import LiveViewConfig
from go2_safety.liveview.server import DEFAULT_ENDPOINT, EVENT_TOPICS, ChannelSpec, LiveView, parse_endpoint

__all__ = ["DEFAULT_ENDPOINT", "EVENT_TOPICS", "ChannelSpec", "LiveView", "add_foxglove_argument", "open_live_view",
           "parse_endpoint"]


def add_foxglove_argument(parser: argparse.ArgumentParser) -> None:
    """``--foxglove [HOST:PORT]``: off unless given; given alone it listens on 127.0.0.1:8765."""
    parser.add_argument("--foxglove", nargs="?", const=DEFAULT_ENDPOINT, default=None, metavar="HOST:PORT",
                        help=f"stream a live view to Foxglove over WebSocket (default endpoint {DEFAULT_ENDPOINT}; "
                             "layout: configs/foxglove/go2_safety_layout.json)")


@contextlib.contextmanager
def open_live_view(endpoint: str | None, config: LiveViewConfig | None = None) -> Iterator[LiveView | None]:
    """A started :class:`LiveView` on ``endpoint`` ('HOST:PORT'), or None when ``endpoint`` is None.

    ``config``: queue sizes and rate limits (the run's ``liveview`` section; default: its defaults).
    """
    if endpoint is None:
        yield None
        return
    host, port = parse_endpoint(endpoint)
    view = LiveView(host, port, config=config)
    print(f"Foxglove live view: {view.url} (Foxglove: Open connection -> Foxglove WebSocket -> {view.url}; "
          "layout configs/foxglove/go2_safety_layout.json)", file=sys.stderr, flush=True)
    try:
        yield view
    finally:
        view.close()
