"""A small Foxglove WebSocket client that subscribes to every channel (``bench liveview`` runs it).

It stands in for the Foxglove app during measurements: without a subscriber the live view
hands nothing to the SDK and costs next to nothing. Protocol: subprotocol ``foxglove.sdk.v1``;
JSON ``advertise`` frames list channels, the client answers with ``subscribe`` (while
subscribing) and ``unsubscribe``; binary frames with opcode 0x01 carry (subscription id u32,
log time u64, payload). Messages are counted, not decoded.

``python -m go2_safety.liveview.client ws://HOST:PORT`` runs it in its own process (so it does
not share the measured process's GIL): it prints ``ready`` once connected, reads ``sub``,
``unsub`` and ``quit`` lines on stdin, and prints its counts as one JSON line when it quits.
"""

from __future__ import annotations

import json
import struct
import sys
import threading
import time

SUBPROTOCOL = "foxglove.sdk.v1"


class SubscribeAll:
    """Runs on its own thread; counts messages and bytes per topic while subscribed."""

    def __init__(self, url: str, timeout: float = 10.0, subscribe: bool = True) -> None:
        from websockets.sync.client import connect

        deadline = time.monotonic() + timeout
        while True:
            try:
                self._ws = connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=timeout).__enter__()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self._lock = threading.Lock()
        self._channels: dict[int, str] = {}  # channel id -> topic
        self._subs: dict[int, int] = {}      # subscription id -> channel id
        self._next_sid = 1
        self.subscribing = subscribe
        self.messages: dict[str, int] = {}
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foxglove-test-client", daemon=True)
        self._thread.start()

    def _subscribe(self, channel_ids) -> None:
        subs = []
        for cid in channel_ids:
            if cid in self._subs.values():
                continue
            sid, self._next_sid = self._next_sid, self._next_sid + 1
            self._subs[sid] = cid
            subs.append({"id": sid, "channelId": cid})
        if subs:
            self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def subscribe_all(self) -> None:
        with self._lock:
            self.subscribing = True
            self._subscribe(list(self._channels))

    def unsubscribe_all(self) -> None:
        with self._lock:
            self.subscribing = False
            if self._subs:
                self._ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": list(self._subs)}))
            self._subs.clear()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self._ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # noqa: BLE001 - closed by the server
                return
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    with self._lock:
                        for ch in msg["channels"]:
                            self._channels[ch["id"]] = ch["topic"]
                        if self.subscribing:
                            self._subscribe([ch["id"] for ch in msg["channels"]])
            elif frame and frame[0] == 0x01:
                (sid,) = struct.unpack_from("<I", frame, 1)
                cid = self._subs.get(sid)
                topic = self._channels.get(cid, "?") if cid is not None else "?"
                self.messages[topic] = self.messages.get(topic, 0) + 1
                self.bytes += len(frame)

    def counts(self) -> dict:
        return {"messages": sum(self.messages.values()), "mb": round(self.bytes / 1e6, 2),
                "per_topic": dict(self.messages)}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        try:
            self._ws.__exit__(None, None, None)
        except Exception:  # noqa: BLE001
            pass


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
