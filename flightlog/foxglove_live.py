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

import logging
import threading

import foxglove
from foxglove.websocket import ServerListener

from flightlog.errors import FlightLogError
from flightlog.live import LiveBus
from flightlog.recorder import (
    TOPIC_EVENTS,
    encode_message,
)
from flightlog.schemas import schema_text

log = logging.getLogger("flightlog.foxglove_live")

SERVER_NAME = "swarm-gcs"
NOT_REPLAYED = frozenset({TOPIC_EVENTS})
"""Topics whose latest message a new subscriber is not sent (a stream of lines, not a state)."""


class FoxgloveLiveError(FlightLogError):
    """The Foxglove live server cannot start (a bad address, a port in use)."""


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
            for topic, rec in bus.records(mission).items():
                live._channel(topic, rec.schema_name)
        bus.subscribe(live.on_message)
        return live

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        return ws_url(self.host, self.port)

    def _channel(self, topic: str, schema_name: str) -> foxglove.Channel | None:
        channel = self._channels.get(topic)
        if channel is not None:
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
            rec = self.bus.records(mission).get(topic)
            if rec is not None:
                channel.log(encode_message(rec.message), log_time=int(rec.log_time_ns))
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
