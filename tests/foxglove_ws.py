"""A plain client of the Foxglove WebSocket protocol for the tests (not the SDK's).

The protocol (https://github.com/foxglove/ws-protocol, `foxglove.websocket.v1`; the
Foxglove SDK's server names it `foxglove.sdk.v1`, the same protocol under a new name, and
refuses a handshake that offers only the old name with HTTP 400, so this client offers
both, as the Foxglove app does, and the server picks): the server sends JSON text
messages (`serverInfo`, `advertise` with each channel's topic, encoding, schema name and
schema); a client sends `subscribe` with its own subscription ids; the server then sends
binary "message data": opcode 0x01, the subscription id (uint32 LE), the log time
(uint64 LE, ns) and the payload. Written from the spec, so the
tests show that what the node serves is the protocol, not whatever the SDK's own client
would accept. Every wait is bounded.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
MESSAGE_DATA = 0x01


@dataclass
class Received:
    topic: str
    log_time_ns: int
    payload: bytes

    def json(self) -> Any:
        return json.loads(self.payload)


@dataclass
class Client:
    ws: ClientConnection
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  # topic -> channel
    _subs: dict[int, str] = field(default_factory=dict)  # subscription id -> topic
    messages: list[Received] = field(default_factory=list)

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            doc = json.loads(frame)
            if doc.get("op") == "serverInfo":
                self.server_info = doc
            elif doc.get("op") == "advertise":
                for ch in doc["channels"]:
                    self.channels[ch["topic"]] = ch
            elif doc.get("op") == "unadvertise":
                gone = set(doc["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            return
        if frame and frame[0] == MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = self._subs.get(sub_id, "?")
            self.messages.append(Received(topic, log_time, bytes(frame[13:])))

    def pump(self, until: Callable[[], bool], timeout_s: float) -> bool:
        """Read frames until `until()` holds or `timeout_s` passes."""
        deadline = time.monotonic() + timeout_s
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                self._handle(self.ws.recv(timeout=min(left, 0.2)))
            except TimeoutError:
                continue
        return True

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._subs) + 1
            self._subs[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def of(self, topic: str) -> list[Received]:
        return [m for m in self.messages if m.topic == topic]

    def close(self) -> None:
        self.ws.close()


def open_client(port: int, timeout_s: float = 30.0, max_queue: int | None = 64) -> Client:
    """Connect to ws://127.0.0.1:PORT with the protocol's subprotocols, retrying until the
    server is up (the node starts in its own process). `max_queue` frames are read ahead
    into the client's buffer; beyond that the client stops reading its socket (a stuck
    viewer: max_queue=1 and never pump)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            ws = connect(
                f"ws://127.0.0.1:{port}",
                subprotocols=list(SUBPROTOCOLS),  # type: ignore[arg-type]
                open_timeout=5,
                max_size=None,
                max_queue=max_queue,
                compression=None,
                proxy=None,
                legacy=True,  # the connection itself, not a context manager
            )
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    assert ws.subprotocol in SUBPROTOCOLS, ws.subprotocol
    return Client(ws)
