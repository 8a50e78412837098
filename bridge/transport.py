"""Zenoh session setup for the robot link: key presets, security checks, QoS.

Keys: zenoh-bridge-dds maps the DDS topic ``T`` to the key ``T`` (``S/T`` with
``--scope S``); zenoh-bridge-ros2dds drops the ``rt/`` prefix. Both carry the raw
XCDR1 payload.

Every Zenoh session the package opens (robot link, guard, planner client, camera, nodes)
is built by :func:`session_config`: loopback endpoints by default, multicast and gossip
scouting off, and the endpoint rule of :func:`check_endpoint_security`: an endpoint whose
address is not loopback (resolved with ``ipaddress`` / ``getaddrinfo``, so ``tcp/0``,
``tcp/0x0``, ``tcp/[::0]`` and host names are seen for what they are) needs a ``tls/`` or
``quic/`` link with mutual TLS and a deny-by-default access-control list in the session
config (``bridge.zenoh_config``, see ``configs/zenoh-secure.json5``), unless ``insecure``.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import socket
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


#: Link protocols that never leave the host.
_LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe", "vsock")
#: Link protocols that carry TLS (certificates from ``transport/link/tls``).
_TLS_PROTOCOLS = ("tls", "quic")


def _split(endpoint: str) -> tuple[str, str]:
    """(protocol, host) of a Zenoh endpoint ``proto/host:port[?meta][#config]``."""
    locator = endpoint.split("#", 1)[0].split("?", 1)[0].strip()
    proto, sep, addr = locator.partition("/")
    if not sep or not addr:
        raise ConfigError(f"Zenoh endpoint {endpoint!r} is not PROTOCOL/ADDRESS:PORT (e.g. tcp/127.0.0.1:7447)")
    if addr.startswith("["):
        host = addr[1:addr.find("]")] if "]" in addr else addr[1:]
    else:
        host = addr.rsplit(":", 1)[0] if ":" in addr else addr
    return proto.lower(), host.split("%", 1)[0]


def resolve_host(host: str) -> list[ipaddress.IPv4Address | ipaddress.IPv6Address]:
    """Every address ``host`` stands for (a literal, a number such as ``0`` or ``0x0``, or a name)."""
    try:
        return [ipaddress.ip_address(host)]
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host or "0.0.0.0", None)
    except (socket.gaierror, UnicodeError, ValueError) as err:
        raise ConfigError(f"cannot resolve the Zenoh endpoint host {host!r} ({err}); use an IP address") from None
    out = []
    for info in infos:
        out.append(ipaddress.ip_address(str(info[4][0]).split("%", 1)[0]))
    return out


def _is_loopback(addr: ipaddress.IPv4Address | ipaddress.IPv6Address) -> bool:
    mapped = getattr(addr, "ipv4_mapped", None)
    return (mapped or addr).is_loopback


def endpoint_is_loopback(endpoint: str) -> bool:
    """Whether every address of the endpoint is a loopback address (or the link is host-local)."""
    proto, host = _split(endpoint)
    if proto in _LOCAL_PROTOCOLS:
        return True
    return all(_is_loopback(a) for a in resolve_host(host))


def _json(zc: zenoh.Config, key: str):
    try:
        return json.loads(zc.get_json(key))
    except (zenoh.ZError, ValueError, TypeError):
        return None


def secured(zc: zenoh.Config) -> str:
    """'' when the session config has mutual TLS and a deny-by-default access-control list, else what is missing."""
    missing = []
    tls = _json(zc, "transport/link/tls") or {}
    if not tls.get("enable_mtls"):
        missing.append("transport/link/tls/enable_mtls = true")
    if not tls.get("root_ca_certificate"):
        missing.append("transport/link/tls/root_ca_certificate")
    acl = _json(zc, "access_control") or {}
    if not acl.get("enabled") or acl.get("default_permission") != "deny" or not acl.get("rules"):
        missing.append("access_control (enabled, default_permission deny, rules)")
    return ", ".join(missing)


def check_endpoint_security(listen, connect, zc: zenoh.Config, *, insecure: bool, what: str = "bridge") -> None:
    """Refuse a non-loopback endpoint unless it is TLS with mTLS and an access-control list (or ``insecure``).

    Addresses are resolved (``ipaddress``, then ``getaddrinfo``): ``tcp/0``, ``tcp/0x0`` and
    ``tcp/[::0]`` are all interfaces, ``tcp/localhost`` is loopback.
    """
    lacking = None
    for role, eps in (("listen on", listen), ("connect to", connect)):
        for ep in eps:
            if endpoint_is_loopback(ep):
                continue
            proto, host = _split(ep)
            everywhere = any(a.is_unspecified for a in resolve_host(host))
            where = "all interfaces" if everywhere else "a non-loopback address"
            if lacking is None:
                lacking = secured(zc)
            problem = "" if proto in _TLS_PROTOCOLS else f"a plain {proto}/ link"
            if not problem and lacking:
                problem = f"TLS without {lacking}"
            if not problem:
                continue
            if insecure:
                log.error("%s: INSECURE: %s %r (%s, %s) because insecure is set", what, role, ep, where, problem)
                continue
            raise ConfigError(
                f"{what}: refusing to {role} {ep!r}: {where} with {problem}. Use 127.0.0.1, or a tls/ endpoint "
                "with mutual TLS and access control (bridge.zenoh_config: configs/zenoh-secure.json5, bridge.tls), "
                "or pass --insecure (bridge.insecure) on a network you trust"
            )


def check_listen_security(listen: tuple[str, ...] | list[str], *, tls: bool, insecure: bool) -> None:
    """Listen endpoints only, against a session with (``tls``) or without mTLS and access control."""
    zc = zenoh.Config()
    if tls:
        zc.insert_json5("transport/link/tls/enable_mtls", "true")
        zc.insert_json5("transport/link/tls/root_ca_certificate", json.dumps("ca.pem"))
        zc.insert_json5("access_control", json.dumps(
            {"enabled": True, "default_permission": "deny",
             "rules": [{"id": "r", "permission": "allow", "flows": ["ingress"], "messages": ["put"], "key_exprs": ["**"]}],
             "subjects": [], "policies": []}))
    check_endpoint_security(listen, (), zc, insecure=insecure)


def session_config(
    cfg: BridgeConfig,
    *,
    listen: tuple[str, ...] | list[str] | None = None,
    connect: tuple[str, ...] | list[str] | None = None,
    mode: str | None = None,
    what: str = "bridge",
) -> zenoh.Config:
    """A zenoh.Config: ``cfg.zenoh_config`` as the base, then mode, endpoints, scouting, TLS.

    The only session builder of the package; refuses insecure endpoints (see
    :func:`check_endpoint_security`). An empty ``listen`` means no listener at all (Zenoh's
    own default would listen on every interface).
    """
    listen = tuple(cfg.listen if listen is None else listen)
    connect = tuple(cfg.connect if connect is None else connect)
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
    check_endpoint_security(listen, connect, zc, insecure=cfg.insecure, what=what)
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
    return _express_publisher(session, key, zenoh.Priority.REAL_TIME)


def state_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for robot state: high priority, DROP, express (the newest sample matters)."""
    return _express_publisher(session, key, zenoh.Priority.INTERACTIVE_HIGH)


def _express_publisher(session: zenoh.Session, key: str, priority: zenoh.Priority) -> zenoh.Publisher:
    """A publisher that drops rather than queues under congestion and sends at once (no batching)."""
    return session.declare_publisher(
        key,
        priority=priority,
        congestion_control=zenoh.CongestionControl.DROP,
        express=True,
    )


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the OS picked it)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_endpoint() -> str:
    """A Zenoh endpoint ``tcp/127.0.0.1:<free port>`` (a trial's or a test's own link)."""
    return f"tcp/127.0.0.1:{free_port()}"
