"""Zenoh session setup for the robot link: key presets, security checks, QoS.

Keys: zenoh-bridge-dds maps the DDS topic ``T`` to the key ``T`` (``S/T`` with
``--scope S``); zenoh-bridge-ros2dds drops the ``rt/`` prefix. Both carry the raw
XCDR1 payload. Sessions default to loopback endpoints with multicast and gossip scouting
off; listening on all interfaces (``0.0.0.0``, ``[::]``) without TLS is refused unless
``insecure`` is set. A JSON5 Zenoh config (``bridge.zenoh_config``, see
``configs/zenoh-secure.json5``) can supply TLS, user/password and access control.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import zenoh

from go2_safety.config.bridge import BridgeConfig
from go2_safety.errors import BridgeError, ConfigError

log = logging.getLogger(__name__)

#: (request, response, state) keys per bridge preset, before the scope prefix.
KEY_PRESETS: dict[str, tuple[str, str, str]] = {
    "zenoh-bridge-dds": ("rt/api/sport/request", "rt/api/sport/response", "rt/sportmodestate"),
    "zenoh-bridge-ros2dds": ("api/sport/request", "api/sport/response", "sportmodestate"),
}
_ALL_INTERFACES = ("0.0.0.0", "[::]", "::", "")


def bridge_section(config) -> BridgeConfig:
    """The bridge section of a whole :class:`~go2_safety.config.Config`, or a BridgeConfig as is."""
    section = getattr(config, "bridge", config)
    if not isinstance(section, BridgeConfig):
        raise ConfigError(f"expected a Config or BridgeConfig, got {type(config).__name__}")
    return section


@dataclass(frozen=True)
class Keys:
    """Key expressions of the sport service on Zenoh."""

    request: str
    response: str
    state: str


def resolve_keys(cfg: BridgeConfig) -> Keys:
    """Keys from the preset, the scope prefix and the per-key overrides."""
    preset = KEY_PRESETS.get(cfg.key_preset)
    overrides = (cfg.request_key, cfg.response_key, cfg.state_key)
    if preset is None and not all(overrides):
        raise ConfigError(
            "bridge.key_preset is 'custom': set bridge.request_key, bridge.response_key and bridge.state_key"
        )
    scope = cfg.scope.strip("/")
    keys = []
    for override, default in zip(overrides, preset or overrides):
        key = override or (f"{scope}/{default}" if scope else default)
        try:
            zenoh.KeyExpr(key)
        except zenoh.ZError as err:
            raise ConfigError(f"bridge: {key!r} is not a valid Zenoh key expression ({err})") from None
        keys.append(key)
    return Keys(*keys)


def _host(endpoint: str) -> str:
    locator = endpoint.split("#", 1)[0]
    proto, _, addr = locator.partition("/")
    return addr.rsplit(":", 1)[0] if addr else proto


def check_listen_security(listen: tuple[str, ...] | list[str], *, tls: bool, insecure: bool) -> None:
    """Refuse plain (non-TLS) listeners on all interfaces unless ``insecure``."""
    for ep in listen:
        if ep.startswith(("tls/", "quic/", "unixsock-stream/")):
            continue
        if _host(ep) in _ALL_INTERFACES and not insecure:
            raise ConfigError(
                f"refusing to listen on {ep!r}: all interfaces without TLS. Listen on 127.0.0.1 or a "
                "specific address, use a tls/ endpoint (bridge.tls or bridge.zenoh_config), or pass --insecure"
            )
        if tls and ep.startswith(("tcp/", "udp/")):
            log.warning("listening on plain %s although TLS is configured", ep)


def session_config(
    cfg: BridgeConfig,
    *,
    listen: tuple[str, ...] | list[str] | None = None,
    connect: tuple[str, ...] | list[str] | None = None,
    mode: str | None = None,
) -> zenoh.Config:
    """A zenoh.Config: ``cfg.zenoh_config`` as the base, then mode, endpoints, scouting, TLS."""
    listen = tuple(cfg.listen if listen is None else listen)
    connect = tuple(cfg.connect if connect is None else connect)
    check_listen_security(listen, tls=cfg.tls is not None, insecure=cfg.insecure)
    if cfg.zenoh_config:
        path = Path(cfg.zenoh_config)
        if not path.is_file():
            raise ConfigError(f"bridge.zenoh_config: no such file {path}")
        try:
            zc = zenoh.Config.from_file(str(path))
        except zenoh.ZError as err:
            raise ConfigError(f"bridge.zenoh_config {path}: not a valid Zenoh config: {err}") from None
    else:
        zc = zenoh.Config()
    try:
        zc.insert_json5("mode", json.dumps(mode or cfg.mode))
        zc.insert_json5("listen/endpoints", json.dumps(list(listen)))
        zc.insert_json5("connect/endpoints", json.dumps(list(connect)))
        zc.insert_json5("scouting/multicast/enabled", "false")
        zc.insert_json5("scouting/gossip/enabled", "false")
        if cfg.tls is not None:
            for name, value in cfg.tls.model_dump().items():
                if value not in ("", False):
                    zc.insert_json5(f"transport/link/tls/{name}", json.dumps(value))
    except zenoh.ZError as err:
        raise ConfigError(f"bridge: Zenoh rejected the session settings: {err}") from None
    return zc


def open_session(zc: zenoh.Config) -> zenoh.Session:
    """``zenoh.open`` with a BridgeError naming the likely cause."""
    try:
        return zenoh.open(zc)
    except zenoh.ZError as err:
        raise BridgeError(
            f"cannot open the Zenoh session ({err}); is the listen port free and the connect endpoint right?"
        ) from None


def command_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for requests: REAL_TIME priority, DROP congestion control, express (no batching)."""
    return session.declare_publisher(
        key,
        priority=zenoh.Priority.REAL_TIME,
        congestion_control=zenoh.CongestionControl.DROP,
        express=True,
    )


def state_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for robot state: high priority, DROP, express (the newest sample matters)."""
    return session.declare_publisher(
        key,
        priority=zenoh.Priority.INTERACTIVE_HIGH,
        congestion_control=zenoh.CongestionControl.DROP,
        express=True,
    )
