"""Foxglove live: the topics of the log, served to the Foxglove app while the swarm flies.

A :class:`FoxgloveLive` is a subscriber of the ground station's
:class:`~flightlog.live.LiveBus`, and a WebSocket server of the official
``foxglove-sdk``. Each bus topic becomes one channel (made the first time
the topic is seen) with the JSON schema the recorder registers for it, and
each message goes out as the very bytes the recorder writes
(:func:`~flightlog.recorder.encode_message`) at its log time. So the layout
used to review a log shows the live swarm unchanged.

Cost: a message is encoded only when a client is subscribed to its channel
(the SDK says so), so a server nobody watches does a dictionary look-up per
message. The bus does publish the fleet's poses, transforms and fixes at the
snapshot rate once anyone subscribes to it, which this server does.

A client that subscribes mid-mission is sent the latest message of that
topic at once (``on_subscribe``), so it gets ``/swarm/mission`` (written
once, at the start) and the latest ``/swarm/scene`` without waiting. The
SDK sends to every subscriber of a channel, so the clients already
subscribed get that latest message again: harmless for the state topics, and
the reason ``/events`` is not replayed (a late client sees the events from
when it subscribed; the console's feed keeps the recent ones).

The server has one :class:`foxglove.Context` of its own: its channels reach
only its clients, and two servers (two tests) never share state.
Foxglove's WebSocket protocol has no authentication: anyone who can reach
the port sees the swarm (nothing can be sent back: no client publishing,
services or parameters are offered).
"""

from __future__ import annotations

import ipaddress
import logging
import threading
import time

import foxglove
from foxglove.websocket import ServerListener

from flightlog.errors import FlightLogError
from flightlog.live import LiveBus
from flightlog.recorder import (
    TOPIC_EVENTS,
    TOPIC_MAVLINK_RAW,
    TOPIC_METRICS,
    TOPIC_MISSION,
    TOPIC_POSES,
    TOPIC_SCENE,
    TOPIC_TF,
    encode_message,
)
from flightlog.schemas import schema_text

log = logging.getLogger("flightlog.foxglove_live")

SERVER_NAME = "swarm-gcs"
_SCHEMA_OF_TOPIC = {
    TOPIC_MISSION: "swarm.Mission",
    TOPIC_POSES: "foxglove.PosesInFrame",
    TOPIC_TF: "foxglove.FrameTransforms",
    TOPIC_SCENE: "foxglove.SceneUpdate",
    TOPIC_METRICS: "swarm.Metrics",
    TOPIC_EVENTS: "foxglove.Log",
    TOPIC_MAVLINK_RAW: "swarm.MavlinkPacket",
}
_SCHEMA_OF_VEHICLE_TOPIC = {"fix": "foxglove.LocationFix", "command": "swarm.VelocityCommand"}
NOT_REPLAYED = frozenset({TOPIC_EVENTS})
"""Topics whose latest message a new subscriber is not sent (a stream of lines, not a state)."""


class FoxgloveLiveError(FlightLogError):
    """The Foxglove live server cannot start (a bad address, a port in use)."""


def schema_of_topic(topic: str) -> str | None:
    """The schema the recorder writes ``topic`` under (None: not one of ours)."""
    known = _SCHEMA_OF_TOPIC.get(topic)
    if known is not None:
        return known
    parts = topic.split("/")  # "", "vehicles", N, kind
    if len(parts) == 4 and parts[1] == "vehicles" and parts[2].isdigit():
        return _SCHEMA_OF_VEHICLE_TOPIC.get(parts[3])
    return None


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8765`` for IPv6) to (host, port); the error names ``--foxglove``."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host:
        raise FoxgloveLiveError(f"--foxglove must be HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise FoxgloveLiveError(f"--foxglove port must be a number, got {port!r}") from None
    if not 0 <= number <= 65535:
        raise FoxgloveLiveError(f"--foxglove port must be 0-65535, got {number}")
    return host, number


def is_loopback(host: str) -> bool:
    """Whether ``host`` is reachable from this machine only (then no auth is needed)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def ws_url(host: str, port: int) -> str:
    return f"ws://[{host}]:{port}" if ":" in host else f"ws://{host}:{port}"


class FoxgloveLive:
    """A Foxglove WebSocket server fed by a live bus; :meth:`start`, then :meth:`stop`."""

    def __init__(self, bus: LiveBus, server: foxglove.WebSocketServer, context, host: str):
        self.bus = bus
        self.host = host
        self._server = server
        self._context = context
        self._lock = threading.Lock()  # channels are made on the loop thread and the SDK's
        self._channels: dict[str, foxglove.Channel] = {}
        self._stopped = False
        self.messages_sent = 0

    @classmethod
    def start(cls, bus: LiveBus, host: str = "127.0.0.1", port: int = 8765) -> FoxgloveLive:
        """Serve ``bus`` on ``host:port`` (port 0: any free one; see :attr:`port`)."""
        context = foxglove.Context()
        listener = _Listener()
        try:
            server = foxglove.start_server(
                name=SERVER_NAME, host=host, port=port, context=context, server_listener=listener
            )
        except (RuntimeError, OSError, OverflowError, TypeError) as e:
            reason = str(e).removeprefix("FoxgloveError: ")
            raise FoxgloveLiveError(
                f"cannot serve Foxglove live on {ws_url(host, port)}: {reason}"
            ) from None
        live = cls(bus, server, context, host)
        listener.live = live
        for mission in [None, *bus.missions()]:  # what was written before we listened
            for topic in bus.latest(mission):
                live._channel(topic, schema_of_topic(topic))
        bus.subscribe(live.on_message)
        return live

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        return ws_url(self.host, self.port)

    def _channel(self, topic: str, schema_name: str | None) -> foxglove.Channel | None:
        channel = self._channels.get(topic)
        if channel is not None or schema_name is None:
            return channel
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None and not self._stopped:
                schema = foxglove.Schema(
                    name=schema_name, encoding="jsonschema", data=schema_text(schema_name)
                )
                channel = foxglove.Channel(
                    topic, schema=schema, message_encoding="json", context=self._context
                )
                self._channels[topic] = channel
            return channel

    def on_message(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        """The bus subscriber (the loop thread): encode and send only what a client watches."""
        channel = self._channel(topic, schema_name)
        if channel is not None and channel.has_sinks():
            channel.log(encode_message(message), log_time=int(log_time_ns))
            self.messages_sent += 1

    def replay_latest(self, topic: str) -> None:
        """Send the latest message of ``topic`` (one per mission) to its subscribers now."""
        if topic in NOT_REPLAYED:
            return
        channel = self._channels.get(topic)
        if channel is None:
            return
        for mission in [None, *self.bus.missions()]:
            message = self.bus.latest(mission).get(topic)
            if message is not None:
                channel.log(encode_message(message), log_time=_log_time_ns(message))
                self.messages_sent += 1

    def stop(self) -> None:
        """Leave the bus, close the channels and stop the server; safe to call twice."""
        if self._stopped:
            return
        self.bus.unsubscribe(self.on_message)
        with self._lock:
            self._stopped = True
            channels, self._channels = list(self._channels.values()), {}
        for channel in channels:
            channel.close()
            foxglove.channel._channels_by_id.pop(channel.id(), None)  # the SDK's registry
        self._server.stop()

    def __enter__(self) -> FoxgloveLive:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _log_time_ns(message: dict) -> int:
    """A replayed message's log time: its own time stamp (the bus keeps messages, not their
    log times), that of its first transform or entity, else now."""
    stamp = message.get("timestamp")
    for key in ("transforms", "entities"):
        items = message.get(key)
        if stamp is None and isinstance(items, list) and items and isinstance(items[0], dict):
            stamp = items[0].get("timestamp")
    if isinstance(stamp, dict) and "sec" in stamp:
        return int(stamp["sec"]) * 1_000_000_000 + int(stamp.get("nsec", 0))
    return time.time_ns()


class _Listener(ServerListener):
    """The SDK's server listener: a new subscriber gets the topic's latest message."""

    live: FoxgloveLive | None = None

    def on_subscribe(self, client, channel) -> None:
        live = self.live
        if live is not None:
            try:
                live.replay_latest(channel.topic)
            except Exception:  # the SDK's thread: never let it raise into Rust
                log.exception("cannot send the latest %s to a new subscriber", channel.topic)
