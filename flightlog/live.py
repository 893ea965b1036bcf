"""The live topics: what the recorder writes, kept and handed on while the swarm flies.

A mission's :class:`~flightlog.telemetry.SwarmTelemetry` writes its topics
into a sink; for a live ground station that sink is a :class:`Tee` of the
mission's :class:`~flightlog.recorder.Recorder` and a :class:`LiveBus`. So one
set of topic builders feeds the MCAP file, the operator's console (which
reads the latest messages and the recent events) and a Foxglove live server
(a subscriber), and the three can never disagree on a topic's shape.

The bus is written from the ground station's loop thread and read from the
API's threads; one lock guards it, and nothing slow runs under it.
Subscribers are called on the writing thread, after the lock is released:
they must be quick (a Foxglove channel's ``log`` is) and a failing one is
logged once and dropped, never allowed to stop the flight.

Fleet topics (:data:`FLEET_TOPICS`: poses, transforms, map fixes) are
published for the whole fleet by the ground station at its snapshot rate,
missions or not; a mission's own writes of them go to its log only, so a
live viewer sees every vehicle once, not a flicker of two sets.
"""

from __future__ import annotations

import collections
import logging
import threading
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from flightlog.recorder import TOPIC_EVENTS, TOPIC_POSES, TOPIC_TF

log = logging.getLogger("flightlog.live")

FLEET_TOPICS = frozenset({TOPIC_POSES, TOPIC_TF})
"""Topics the live bus takes from the fleet, not from a mission (plus ``/vehicles/N/fix``)."""
EVENTS_KEPT = 1000
"""Recent /events lines the bus keeps for a console that (re)connects."""

Subscriber = Callable[[str, str, int, dict], None]
"""Called as ``subscriber(topic, schema_name, log_time_ns, message)`` for every live message."""


class Latest(NamedTuple):
    """The last message of a topic, as it was written."""

    schema_name: str
    log_time_ns: int
    message: dict


class TopicSink(Protocol):
    """Anything messages can be written to: a Recorder, a Tee, a mission's live sink."""

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None: ...


def is_fleet_topic(topic: str) -> bool:
    return topic in FLEET_TOPICS or (topic.startswith("/vehicles/") and topic.endswith("/fix"))


class Tee:
    """Writes each message to ``live`` sinks first, then to ``recorder``.

    The order matters: a recorder whose disk fails raises (and the mission
    stops recording), but the live sinks have had the message already.
    """

    def __init__(self, recorder: TopicSink, *live: TopicSink) -> None:
        self.recorder = recorder
        self.live = live

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        for sink in self.live:
            sink.write(topic, schema_name, log_time_ns, message)
        self.recorder.write(topic, schema_name, log_time_ns, message)

    def live_only(self) -> LiveOnly:
        """The live sinks without the recorder: where a mission's topics go on once its disk
        failed, so the operator keeps seeing the mission (and hears why it is not recorded)."""
        return LiveOnly(self.live)


class LiveOnly:
    """Writes each message to the live sinks of a :class:`Tee` whose recorder failed."""

    def __init__(self, live: tuple[TopicSink, ...]) -> None:
        self.live = live

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        for sink in self.live:
            sink.write(topic, schema_name, log_time_ns, message)


class LiveBus:
    """The latest message of each topic per mission, the recent events, and subscribers."""

    def __init__(self, *, events_kept: int = EVENTS_KEPT) -> None:
        self._lock = threading.Lock()
        self._latest: dict[str | None, dict[str, Latest]] = {}
        self._events: collections.deque[dict[str, Any]] = collections.deque(maxlen=events_kept)
        self._seq = 0
        self._subscribers: list[Subscriber] = []

    # ------------------------------------------------------------ writing (the loop thread)

    def publish(
        self, topic: str, schema_name: str, log_time_ns: int, message: dict, *, mission: str | None
    ) -> None:
        """One message of ``mission`` (None: the fleet's) to the latest, the events, the
        subscribers."""
        with self._lock:
            self._latest.setdefault(mission, {})[topic] = Latest(schema_name, log_time_ns, message)
            if topic == TOPIC_EVENTS:
                self._seq += 1
                self._events.append(
                    {
                        "seq": self._seq,
                        "mission": mission,
                        "t_ns": int(log_time_ns),
                        "level": int(message.get("level", 0)),
                        "message": str(message.get("message", "")),
                    }
                )
            subscribers = list(self._subscribers)
        for subscriber in subscribers:
            try:
                subscriber(topic, schema_name, log_time_ns, message)
            except Exception:
                log.exception("a live subscriber failed on %s: it is dropped", topic)
                self.unsubscribe(subscriber)

    def sink(self, mission: str) -> MissionSink:
        """A sink for one mission's telemetry (its fleet topics are left to the fleet)."""
        return MissionSink(self, mission)

    def end(self, mission: str) -> None:
        """The mission is over: its latest messages go (its events stay in the feed)."""
        with self._lock:
            self._latest.pop(mission, None)

    # ------------------------------------------------------------ subscribing and reading

    def subscribe(self, subscriber: Subscriber) -> None:
        with self._lock:
            self._subscribers.append(subscriber)

    def unsubscribe(self, subscriber: Subscriber) -> None:
        with self._lock:
            if subscriber in self._subscribers:
                self._subscribers.remove(subscriber)

    @property
    def subscribed(self) -> bool:
        """Someone listens beyond the latest/events readers (a Foxglove server)."""
        return bool(self._subscribers)

    def latest(self, mission: str | None) -> dict[str, dict]:
        """The last message of each topic of ``mission`` (None: the fleet), by topic."""
        with self._lock:
            return {topic: rec.message for topic, rec in self._latest.get(mission, {}).items()}

    def records(self, mission: str | None) -> dict[str, Latest]:
        """As :meth:`latest`, with each message's schema and log time (to send it again)."""
        with self._lock:
            return dict(self._latest.get(mission, {}))

    def missions(self) -> list[str]:
        """The missions with live messages (those not yet ended)."""
        with self._lock:
            return [m for m in self._latest if m is not None]

    def events(self, after_seq: int = 0) -> list[dict[str, Any]]:
        """The kept /events lines with ``seq`` above ``after_seq``, oldest first."""
        with self._lock:
            return [e for e in self._events if e["seq"] > after_seq]


class MissionSink:
    """One mission's telemetry into the bus, tagged with its id."""

    def __init__(self, bus: LiveBus, mission: str) -> None:
        self.bus, self.mission = bus, mission

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        if not is_fleet_topic(topic):
            self.bus.publish(topic, schema_name, log_time_ns, message, mission=self.mission)
