"""A lean Foxglove WebSocket client that subscribes to every channel (``bench liveview`` runs it).

It stands in for the Foxglove app during measurements: without a subscriber the live view
hands nothing to the SDK and costs next to nothing. It speaks the protocol over a plain socket
(RFC 6455 framing, subprotocol ``foxglove.sdk.v1``): JSON ``advertise`` frames list channels,
the client answers with ``subscribe`` while subscribing and ``unsubscribe`` when told to leave;
binary frames with opcode 0x01 carry (subscription id u32, log time u64, payload). Messages
are counted, not decoded, and the socket is read every ``poll_s`` (50 ms; one ``recv`` then
takes whatever has arrived, three camera frames' worth), so the stand-in costs this shared machine
little CPU (the Foxglove app itself would normally run on the operator's computer). The
server's side does not change with the reading rhythm: its writes go to the socket buffer.

``python -m go2_safety.liveview.client ws://HOST:PORT`` runs it in its own process (so it does
not share the measured process's GIL): it prints ``ready`` once connected, reads ``sub``,
``unsub`` and ``quit`` lines on stdin, and prints its counts as one JSON line when it quits.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import socket
import struct
import sys
import threading
import time
from urllib.parse import urlsplit

SUBPROTOCOL = "foxglove.sdk.v1"
_GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455 section 1.3


def _connect(url: str, timeout: float) -> tuple[socket.socket, bytearray]:
    """Open the WebSocket (HTTP upgrade); returns the socket and any bytes read past the handshake."""
    u = urlsplit(url)
    host, port = u.hostname or "127.0.0.1", u.port or 80
    deadline = time.monotonic() + timeout
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=timeout)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    key = base64.b64encode(os.urandom(16))
    sock.sendall(b"GET " + (u.path or "/").encode() + b" HTTP/1.1\r\nHost: " + f"{host}:{port}".encode()
                 + b"\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: " + key
                 + b"\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: " + SUBPROTOCOL.encode() + b"\r\n\r\n")
    buf = b""
    while b"\r\n\r\n" not in buf:
        chunk = sock.recv(4096)
        if not chunk:
            raise ConnectionError(f"{url}: the server closed the connection during the handshake")
        buf += chunk
    head, rest = buf.split(b"\r\n\r\n", 1)
    lines = head.decode("latin-1").split("\r\n")
    headers = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:])}
    accept = base64.b64encode(hashlib.sha1(key + _GUID).digest()).decode()
    if " 101 " not in lines[0] + " " or headers.get("sec-websocket-accept") != accept:
        raise ConnectionError(f"{url}: not a WebSocket upgrade: {lines[0]!r}")
    if headers.get("sec-websocket-protocol") != SUBPROTOCOL:
        raise ConnectionError(f"{url}: the server did not accept the subprotocol {SUBPROTOCOL}")
    sock.settimeout(None)
    return sock, bytearray(rest)


class SubscribeAll:
    """Runs on its own thread; counts messages and bytes per topic while subscribed."""

    def __init__(self, url: str, timeout: float = 10.0, subscribe: bool = True, poll_s: float = 0.05) -> None:
        self._sock, self._buf = _connect(url, timeout)
        self.poll_s = float(poll_s)
        self._send_lock = threading.Lock()
        self._lock = threading.Lock()
        self._channels: dict[int, str] = {}  # channel id -> topic
        self._subs: dict[int, int] = {}      # subscription id -> channel id
        self._topic_of_sub: dict[int, str] = {}
        self._next_sid = 1
        self.subscribing = subscribe
        self.messages: dict[str, int] = {}
        self.bytes = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="foxglove-bench-client", daemon=True)
        self._thread.start()

    # --- sending (client frames are masked: RFC 6455 section 5.3) -------------------------
    def _send_frame(self, opcode: int, payload: bytes) -> None:
        n = len(payload)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        body = (int.from_bytes(payload, "big") ^ int.from_bytes((mask * (n // 4 + 1))[:n], "big")).to_bytes(n, "big")
        with self._send_lock:
            self._sock.sendall(head + mask + body)

    def _send_json(self, obj: dict) -> None:
        self._send_frame(0x1, json.dumps(obj).encode())

    def _subscribe(self, channel_ids) -> None:
        subs = []
        taken = set(self._subs.values())
        for cid in channel_ids:
            if cid in taken:
                continue
            sid, self._next_sid = self._next_sid, self._next_sid + 1
            self._subs[sid] = cid
            self._topic_of_sub[sid] = self._channels.get(cid, "?")
            subs.append({"id": sid, "channelId": cid})
        if subs:
            self._send_json({"op": "subscribe", "subscriptions": subs})

    def subscribe_all(self) -> None:
        with self._lock:
            self.subscribing = True
            self._subscribe(list(self._channels))

    def unsubscribe_all(self) -> None:
        with self._lock:
            self.subscribing = False
            if self._subs:
                self._send_json({"op": "unsubscribe", "subscriptionIds": list(self._subs)})
            self._subs.clear()

    # --- receiving ------------------------------------------------------------------------
    def _run(self) -> None:
        buf, frag = self._buf, bytearray()
        frag_op = 0
        try:
            while True:
                pos = 0
                while True:
                    avail = len(buf) - pos
                    if avail < 2:
                        break
                    b0, b1 = buf[pos], buf[pos + 1]
                    n, hdr = b1 & 0x7F, 2
                    if n == 126:
                        if avail < 4:
                            break
                        n, hdr = int.from_bytes(buf[pos + 2:pos + 4], "big"), 4
                    elif n == 127:
                        if avail < 10:
                            break
                        n, hdr = int.from_bytes(buf[pos + 2:pos + 10], "big"), 10
                    if b1 & 0x80:
                        hdr += 4  # a masked server frame is a protocol error; skip its key
                    if avail < hdr + n:
                        break
                    start, pos = pos + hdr, pos + hdr + n
                    op, fin = b0 & 0x0F, b0 & 0x80
                    if op == 0x8:  # close
                        return
                    if op == 0x9:  # ping
                        self._send_frame(0xA, bytes(buf[start:start + n]))
                        continue
                    if op in (0x1, 0x2) and fin:
                        self._message(op, buf, start, n)
                    elif op in (0x1, 0x2):
                        frag_op, frag[:] = op, buf[start:start + n]
                    elif op == 0x0:
                        frag += buf[start:start + n]
                        if fin:
                            self._message(frag_op, frag, 0, len(frag))
                del buf[:pos]
                chunk = self._sock.recv(4 << 20)
                if not chunk:
                    return
                buf += chunk
                if self.poll_s > 0:
                    time.sleep(self.poll_s)  # let a few frames' messages arrive: one wake-up for them all
        except OSError:
            return

    def _message(self, op: int, buf, start: int, n: int) -> None:
        if op == 0x2:
            if n >= 5 and buf[start] == 0x01:
                (sid,) = struct.unpack_from("<I", buf, start + 1)
                topic = self._topic_of_sub.get(sid, "?")
                self.messages[topic] = self.messages.get(topic, 0) + 1
                self.bytes += n
            return
        msg = json.loads(bytes(buf[start:start + n]))
        op_name = msg.get("op")
        with self._lock:
            if op_name == "advertise":
                for ch in msg["channels"]:
                    self._channels[ch["id"]] = ch["topic"]
                if self.subscribing:
                    self._subscribe([ch["id"] for ch in msg["channels"]])
            elif op_name == "unadvertise":
                for cid in msg.get("channelIds", []):
                    self._channels.pop(cid, None)
                    for sid in [s for s, c in self._subs.items() if c == cid]:
                        del self._subs[sid]

    def counts(self) -> dict:
        return {"messages": sum(self.messages.values()), "mb": round(self.bytes / 1e6, 2),
                "per_topic": dict(self.messages)}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._send_frame(0x8, struct.pack(">H", 1000))
        except OSError:
            pass
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._thread.join(timeout=5.0)
        self._sock.close()


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m go2_safety.liveview.client ws://HOST:PORT", file=sys.stderr)
        return 2
    client = SubscribeAll(args[0], subscribe=False)
    print("ready", flush=True)
    try:
        for line in sys.stdin:
            cmd = line.strip()
            if cmd == "sub":
                client.subscribe_all()
            elif cmd == "unsub":
                client.unsubscribe_all()
            elif cmd == "quit":
                break
    finally:
        client.close()
    print(json.dumps(client.counts()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
