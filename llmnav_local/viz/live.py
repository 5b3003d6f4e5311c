"""A run streamed live to Foxglove: a Foxglove WebSocket server carrying the bag's topics with the
same ROS 2 messages (viz.messages, CDR with the `ros2msg` schemas the bag embeds), stamped in
simulation time, as the robot drives. A recorder with this stream as its sink (RunRecorder.stream_to)
publishes each message the moment it records it; `play_bag` sends a recorded bag's own messages
through the same `publish_raw`, paced by their stamps.

    stream = LiveStream(port=8765)          # UserError if foxglove-sdk is missing or the port is taken
    rec.stream_to(stream)
    ...
    stream.close()

Latched topics (messages.LATCHED: the maps and the room) are sent again to each new subscriber,
as a transient-local ROS publisher would. /clock (rosgraph_msgs/Clock) and the server's time
follow the stamps. Nothing here waits on a viewer unless asked (`wait_for_viewer`): a viewer
that is slow, leaves or never comes changes nothing in the run; one that falls more than
BACKLOG messages behind loses the oldest.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

from llmnav_local.errors import UserError
from llmnav_local.viz.messages import CLOCK_TOPIC, CLOCK_TYPE, LATCHED, TOPICS, clock_msg, ns
from llmnav_local.viz.ros_msgs import schema_text

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
INSTALL_HINT = "pip install 'llmnav-local[live]'"
BACKLOG = 1 << 15  # messages buffered per viewer: a whole drive at 30 Hz, many times over
SETTLE_S = 0.5  # after a viewer's first subscription, the time its other subscriptions take to arrive
DRAIN_S = 0.5  # [s] for the send queue to empty before the server stops (close)


def live_support() -> bool:
    """True when the live stream's libraries (foxglove-sdk, and the bag's CDR encoder) are installed."""
    try:
        import foxglove.websocket  # noqa: F401
        import mcap_ros2._dynamic  # noqa: F401
    except ImportError:
        return False
    return True


class _Listener:
    """The server's callbacks (on its own thread): a new subscriber to a latched topic gets its last message."""

    def __init__(self, stream: "LiveStream"):
        self.stream = stream

    def on_subscribe(self, client, channel) -> None:
        self.stream.subscribed.set()
        last = self.stream.latest.get(channel.topic)
        ch = self.stream.channels.get(channel.topic)
        if last is not None and ch is not None:
            ch.log(last[1], log_time=last[0])

    def on_unsubscribe(self, client, channel) -> None:
        return None


class LiveStream:
    """One Foxglove WebSocket server on `host:port`. Without `paced`, messages go out as fast as
    they are made; with it, no faster than their stamps allow (at `rate` times real time)."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, paced: bool = False, rate: float = 1.0):
        if not live_support():
            raise UserError(f"--live needs the Foxglove SDK and the ROS 2 message encoder: {INSTALL_HINT}")
        import foxglove
        from foxglove.websocket import Capability

        self.host, self.paced, self.rate = host, paced, rate
        self.context = foxglove.Context()
        self.channels: dict = {}
        self.latest: dict[str, tuple[int, bytes]] = {}
        self.subscribed = threading.Event()
        self._encoders: dict = {}
        self._clock_ns = -1
        self._start: tuple[float, int] | None = None  # (wall time, stamp [ns]) of the first message
        try:
            self.server = foxglove.start_server(
                name="llmnav-local", host=host, port=port, capabilities=[Capability.Time],
                server_listener=_Listener(self), context=self.context, message_backlog_size=BACKLOG)
        except RuntimeError as exc:
            why = str(exc).split("Failed to bind port: ", 1)[-1].split(" (os error")[0]
            raise UserError(f"--live: cannot listen on {host}:{port}: {why}; pick another with --live-port"
                            + (" or --live-host" if "lookup" in why else "")) from None
        self.port = self.server.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def advertise(self, topics: dict[str, tuple[str, str]] | None = None) -> None:
        """Offer these topics ({topic: (message type, schema text)}; None: the run's) now, so a viewer
        can subscribe before the first message comes; and /clock."""
        if topics is None:
            topics = {topic: (msgtype, schema_text(msgtype)) for topic, msgtype in TOPICS.items()}
        for topic, (msgtype, schema) in {**topics, CLOCK_TOPIC: (CLOCK_TYPE, schema_text(CLOCK_TYPE))}.items():
            self._channel(topic, msgtype, schema)

    def _channel(self, topic: str, msgtype: str, schema: str):
        ch = self.channels.get(topic)
        if ch is None:
            import foxglove

            ch = self.channels[topic] = foxglove.Channel(
                topic, schema=foxglove.Schema(name=msgtype, encoding="ros2msg", data=schema.encode()),
                message_encoding="cdr", context=self.context)
        return ch

    def _encode(self, msgtype: str, msg: dict) -> bytes:
        enc = self._encoders.get(msgtype)
        if enc is None:
            from llmnav_local.viz.bag import cdr_encoder

            enc = self._encoders[msgtype] = cdr_encoder(msgtype)
        return enc(msg)

    def publish(self, t: float, topic: str, msg: dict) -> None:
        """One of the run's messages (a dict of `TOPICS[topic]`) at simulation time `t` [s]."""
        self.publish_raw(ns(t), topic, TOPICS[topic], schema_text(TOPICS[topic]), self._encode(TOPICS[topic], msg))

    def publish_raw(self, stamp_ns: int, topic: str, msgtype: str, schema: str, data: bytes) -> None:
        """A CDR-encoded message: the one path of a live run and a played-back bag."""
        self._pace(stamp_ns)
        if stamp_ns > self._clock_ns:
            self._clock_ns = stamp_ns
            self._channel(CLOCK_TOPIC, CLOCK_TYPE, schema_text(CLOCK_TYPE)).log(
                self._encode(CLOCK_TYPE, clock_msg(stamp_ns / 1e9)), log_time=stamp_ns)
            self.server.broadcast_time(stamp_ns)
        if topic in LATCHED:
            self.latest[topic] = (stamp_ns, data)
        self._channel(topic, msgtype, schema).log(data, log_time=stamp_ns)

    def _pace(self, stamp_ns: int) -> None:
        if not self.paced:
            return
        if self._start is None:
            self._start = (time.monotonic(), stamp_ns)
        due = self._start[0] + (stamp_ns - self._start[1]) / 1e9 / self.rate
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)

    def wait_for_viewer(self, timeout: float | None = None) -> bool:
        """Block until a viewer subscribes to a topic (then SETTLE_S more); False when `timeout` [s] ran out."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self.subscribed.wait(0.2):  # short waits: Ctrl-C gets through
            if end is not None and time.monotonic() > end:
                return False
        time.sleep(SETTLE_S)
        return True

    def close(self) -> None:
        """Stop the server (its viewers see the connection close). With a viewer subscribed, the
        server's send queue is given DRAIN_S first: stopping drops what it has not sent yet, and a
        loaded machine leaves the last messages there. Without one, closing costs nothing."""
        if self.subscribed.is_set():
            time.sleep(DRAIN_S)
        self.server.stop()


def play_bag(stream: LiveStream, path: str | Path) -> int:
    """Send a bag's messages through `stream` in stamp order, at the stream's pace; returns how many."""
    from llmnav_local.viz.bag import read_raw

    n = 0
    for stamp_ns, topic, msgtype, schema, data in read_raw(path):
        stream.publish_raw(stamp_ns, topic, msgtype, schema, data)
        n += 1
    return n
