"""A small Foxglove WebSocket protocol client for the tests: connect, read
the advertised channels, subscribe by topic, and collect the binary message-data frames, decoded
from each channel's own ros2msg schema with mcap_ros2 (Foxglove's decoder, not this package's)."""
from __future__ import annotations

import json
import struct
import time

from mcap_ros2._dynamic import generate_dynamic
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"  # the Foxglove WebSocket protocol, as the SDK names it
MESSAGE_DATA, TIME = 0x01, 0x02


class FoxgloveClient:
    def __init__(self, url: str, timeout: float = 30.0):
        end = time.monotonic() + timeout
        while True:  # the command may still be starting its server
            try:
                self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5, max_size=None).__enter__()
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.1)
        self.channels: dict[str, dict] = {}  # topic -> the advertised channel
        self.server_info: dict | None = None
        self.subs: dict[int, str] = {}  # subscription id -> topic
        self.received: list[tuple[str, int, bytes]] = []  # (topic, log time [ns], CDR payload)
        self.times: list[int] = []
        self._decoders: dict[str, object] = {}

    def read_until(self, done, timeout: float = 60.0) -> None:
        """Handle frames until `done(self)` is true; TimeoutError after `timeout` s, ConnectionClosed at the end."""
        end = time.monotonic() + timeout
        while not done(self):
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError("the server did not send what was expected")
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                continue
            self._handle(frame)

    def read_to_close(self, timeout: float = 120.0) -> None:
        """Everything until the server closes the connection."""
        from websockets.exceptions import ConnectionClosed

        try:
            self.read_until(lambda c: False, timeout)
        except ConnectionClosed:
            pass

    def _handle(self, frame) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch
            return
        if frame[0] == MESSAGE_DATA:
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            self.received.append((self.subs[sub], log_time, bytes(frame[13:])))
        elif frame[0] == TIME:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sid = len(self.subs) + 1
            self.subs[sid] = topic
            subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self, topic: str) -> list[tuple[int, object]]:
        """(log time [ns], decoded message) of every message received on `topic`, in arrival order."""
        ch = self.channels[topic]
        dec = self._decoders.get(topic)
        if dec is None:
            assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")
            dec = self._decoders[topic] = generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]
        return [(t, dec(data)) for tp, t, data in self.received if tp == topic]

    def close(self) -> None:
        self.ws.close()
