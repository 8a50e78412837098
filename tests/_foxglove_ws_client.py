"""A minimal Foxglove WebSocket protocol client (what the Foxglove app does), for tests.

Written from the protocol specification (github.com/foxglove/ws-protocol, docs/spec.md),
not from go2_safety's code: text frames are JSON control messages (``serverInfo``,
``advertise``, ``unadvertise``, ``status``; the client sends ``subscribe``); binary frames
start with an opcode byte, and opcode 0x01 (Message Data) is followed by the subscription
id (uint32 little-endian), the log time (uint64 little-endian, ns) and the message payload.
A protobuf channel's ``schema`` is the base64 of a serialized FileDescriptorSet; a JSON
channel's is JSON Schema text. The SDK's server speaks the subprotocol ``foxglove.sdk.v1``.
"""

from __future__ import annotations

import base64
import json
import struct
import time
from dataclasses import dataclass, field

from _foxglove_images import message_class
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01


@dataclass
class Received:
    topic: str
    schema_name: str
    log_time_ns: int
    message: object  # decoded protobuf message or JSON object
    payload: bytes = b""  # the message bytes as sent


@dataclass
class FoxgloveClient:
    url: str
    server_info: dict = field(default_factory=dict)
    channels: dict[int, dict] = field(default_factory=dict)    # channel id -> advertised channel
    subscriptions: dict[int, int] = field(default_factory=dict)  # subscription id -> channel id
    statuses: list[dict] = field(default_factory=list)
    _classes: dict[int, type] = field(default_factory=dict)

    def __enter__(self) -> "FoxgloveClient":
        # max_queue=None: keep reading frames while the test is busy elsewhere (a full queue stops the
        # reads, pongs included, and the keepalive then closes the connection on a loaded machine)
        self.ws = connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=10, max_size=None,
                          max_queue=None).__enter__()
        assert self.ws.subprotocol == SUBPROTOCOL, self.ws.subprotocol
        return self

    def __exit__(self, *exc) -> None:
        self.ws.__exit__(*exc)

    def topics(self) -> dict[str, int]:
        return {c["topic"]: cid for cid, c in self.channels.items()}

    def subscribe(self, topics) -> None:
        by_topic = self.topics()
        subs = []
        for topic in topics:
            sid = len(self.subscriptions) + 1
            self.subscriptions[sid] = by_topic[topic]
            subs.append({"id": sid, "channelId": by_topic[topic]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _decode(self, cid: int, payload: bytes):
        ch = self.channels[cid]
        if ch["encoding"] == "json":
            return json.loads(payload)
        assert ch["encoding"] == "protobuf" and ch.get("schemaEncoding") == "protobuf", ch
        cls = self._classes.get(cid)
        if cls is None:
            cls = self._classes[cid] = message_class(ch["schemaName"], base64.b64decode(ch["schema"]))
        return cls.FromString(payload)

    def poll(self, timeout: float) -> Received | None:
        """Handle one frame; returns a decoded message for Message Data frames, else None."""
        frame = self.ws.recv(timeout=timeout)
        if isinstance(frame, str):
            msg = json.loads(frame)
            op = msg.get("op")
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["id"]] = ch
            elif op == "unadvertise":
                for cid in msg["channelIds"]:
                    self.channels.pop(cid, None)
            elif op == "status":
                self.statuses.append(msg)
            return None
        if frame[0] != OP_MESSAGE_DATA:
            return None
        sid, log_time = struct.unpack_from("<IQ", frame, 1)
        cid = self.subscriptions[sid]
        ch = self.channels[cid]
        payload = bytes(frame[13:])
        return Received(ch["topic"], ch["schemaName"], log_time, self._decode(cid, payload), payload)

    def poll_until(self, done, deadline: float, on_message, poll_s: float = 1.0) -> None:
        """Poll until ``done()`` or ``deadline`` (time.monotonic()); each decoded message goes to
        ``on_message(Received)``; a poll that times out is retried."""
        while not done() and time.monotonic() < deadline:
            try:
                r = self.poll(poll_s)
            except TimeoutError:
                continue
            if r is not None:
                on_message(r)

    def wait_for_topics(self, topics, deadline: float) -> None:
        while not set(topics) <= set(self.topics()):
            if time.monotonic() > deadline:
                raise AssertionError(f"not advertised in time: {sorted(set(topics) - set(self.topics()))}; "
                                     f"advertised: {sorted(self.topics())}")
            try:
                self.poll(max(0.05, deadline - time.monotonic()))
            except TimeoutError:
                pass


def connect_when_up(url: str, deadline: float) -> FoxgloveClient:
    """Connect, retrying until the server listens or ``deadline`` (time.monotonic()) passes."""
    last = None
    while time.monotonic() < deadline:
        try:
            return FoxgloveClient(url).__enter__()
        except (OSError, TimeoutError) as err:  # refused until the server is up
            last = err
            time.sleep(0.1)
    raise AssertionError(f"no Foxglove server at {url}: {last}")
