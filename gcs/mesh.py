"""The agents' Zenoh mesh: states, liveliness and the mission, with the sensing model on receipt.

Key expressions (``<swarm>`` is the swarm id):

- ``swarm/<swarm>/agents/<sysid>/state``: an agent's state at the control rate,
  a fixed binary layout (:data:`STATE_LAYOUT`: sysid, time, position,
  velocity and the sender's estimate of the swarm centre in the mission frame
  ENU), 82 bytes rather than JSON; the older 58-byte layout without the centre
  (:data:`STATE_LAYOUT_V1`) is still accepted, with the centre unknown (NaN), so
  a swarm of mixed versions does not drop each other's states;
- ``swarm/<swarm>/states/<session>``: the states of every agent one process stepped
  together, back to back in that layout (82 bytes each), one sample for them all: a
  process of 500 agents sends 10 samples a second instead of 5000, and each receiver
  takes one callback for them (what a state says is checked alike, its key aside);
- ``swarm/<swarm>/agents/<sysid>``: the agent's liveliness token (PUT alive,
  DELETE gone: within milliseconds for a killed process, after the lease for
  a frozen one);
- ``swarm/<swarm>/mission``: the central part's only message, JSON;
- ``swarm/<swarm>/workers/<index>``: a ground-station worker's liveliness token
  (``swarm gcs --workers K``): the central part sees its workers come and go;
- ``swarm/<swarm>/workers/<index>/status``: what a worker's vehicles are doing (JSON,
  once a second and at every change: its mission, its members' phases).

Zenoh runs in peer mode with explicit endpoints and multicast scouting off
(it does not work on this machine's loopback); one node listens, the others
connect, or all connect to a router (``--zenoh-connect tcp/HOST:7447``).

What an agent accepts is decided here, once: a payload that does not decode,
whose sysid differs from the one in its key, or whose numbers are not finite
is dropped and counted, never used. The centre estimate may be unknown (all
three NaN: the sender has none yet); any other non-finite centre is dropped too.
"""

from __future__ import annotations

import contextlib
import json
import math
import struct
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import zenoh

from gcs.errors import GcsError

STATE_LAYOUT = struct.Struct("<Hd3d3d3d")
"""sysid (uint16), mission time (s), position ENU (m, x3), velocity ENU (m/s, x3), centre
estimate ENU (m, x3, NaN if none), little-endian: 82 bytes."""
STATE_LAYOUT_V1 = struct.Struct("<Hd3d3d")
"""The layout before the centre estimate (58 bytes), still decoded: its centre is unknown."""
NO_CENTRE: tuple[float, float, float] = (math.nan, math.nan, math.nan)
"""The centre of a sender that has no estimate (or speaks the 58-byte layout)."""


class MeshError(GcsError, ValueError):
    """The mesh cannot be opened or configured; the message says why."""


@dataclass(frozen=True, slots=True)
class AgentState:
    """What one agent tells the others."""

    sysid: int
    t_s: float
    """Mission time of the state, s."""
    pos_enu_m: tuple[float, float, float]
    """Position in the mission frame ENU, m."""
    vel_enu_mps: tuple[float, float, float]
    """Velocity in the mission frame ENU, m/s."""
    centre_enu_m: tuple[float, float, float] = NO_CENTRE
    """The sender's estimate of the swarm centre (the lattice law's consensus state), ENU, m;
    :data:`NO_CENTRE` (NaN) if it has none."""


def encode_state(state: AgentState) -> bytes:
    """The 82-byte payload of a state."""
    return STATE_LAYOUT.pack(
        state.sysid, state.t_s, *state.pos_enu_m, *state.vel_enu_mps, *state.centre_enu_m
    )


def decode_state(payload: bytes, key_sysid: int) -> AgentState | None:
    """A state from a payload, or None if it must not be trusted (size, key, non-finite).

    Takes the 82-byte layout and the older 58-byte one (centre :data:`NO_CENTRE`).
    """
    state = decode_or_fault(payload, key_sysid)
    return state if isinstance(state, AgentState) else None


def decode_or_fault(payload: bytes, key_sysid: int | None) -> AgentState | str:
    """:func:`decode_state`, saying why a payload is refused: one of :data:`DROP_REASONS`
    (``key_sysid`` None: a state of a batch, whose key names no agent)."""
    if len(payload) == STATE_LAYOUT.size:
        sysid, t, *rest = STATE_LAYOUT.unpack(payload)
        centre = tuple(rest[6:])
        if all(math.isnan(x) for x in centre):
            centre = NO_CENTRE
        elif not all(math.isfinite(x) for x in centre):
            return "non_finite"
    elif len(payload) == STATE_LAYOUT_V1.size:
        sysid, t, *rest = STATE_LAYOUT_V1.unpack(payload)
        centre = NO_CENTRE
    else:
        return "bad_size"
    if key_sysid is not None and sysid != key_sysid:
        return "sysid_mismatch"
    if not all(math.isfinite(x) for x in (t, *rest[:6])):
        return "non_finite"
    return AgentState(sysid, t, tuple(rest[:3]), tuple(rest[3:6]), centre)


def _sysid_from_key(key: str) -> int | None:
    parts = key.split("/")
    try:
        return int(parts[3]) if len(parts) >= 4 and parts[2] == "agents" else None
    except ValueError:
        return None


DROP_REASONS = ("bad_key", "bad_size", "sysid_mismatch", "non_finite", "bad_mission")
"""Why a sample is dropped: a state under a key that names no agent (``bad_key``), of
neither layout's length (``bad_size``), whose sysid is not its key's (``sysid_mismatch``),
with a NaN or an infinity (``non_finite``); a mission record that is not JSON
(``bad_mission``)."""


def _no_drops() -> dict[str, int]:
    return dict.fromkeys(DROP_REASONS, 0)


@dataclass
class MeshCounters:
    """What the mesh received and dropped; written under the mesh's lock on Zenoh's threads."""

    received: int = 0
    """Trusted states passed on."""
    dropped: dict[str, int] = field(default_factory=_no_drops)
    """Samples dropped, by reason (every one of :data:`DROP_REASONS`, from 0)."""

    @property
    def dropped_malformed(self) -> int:
        """Every sample dropped, whatever the reason."""
        return sum(self.dropped.values())


PULL_QUEUE = 100_000
"""Samples a pulled subscription holds before Zenoh drops the oldest: ten seconds of a
thousand agents' batches, far more than a loop falls behind before it is judged."""
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
"""Where a ground station's Zenoh peer listens when given no endpoint at all."""


def default_listen(listen: list[str], connect: list[str]) -> list[str]:
    """The endpoints to listen on: those given, else :data:`DEFAULT_LISTEN` unless told to
    connect somewhere (a peer that only connects needs no port of its own)."""
    return list(listen) or ([] if connect else [DEFAULT_LISTEN])


def zenoh_config(*, listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Config:
    """Peer mode, multicast scouting off, explicit endpoints (``tcp/127.0.0.1:7447``)."""
    if not listen and not connect:
        raise MeshError("the mesh needs an endpoint to listen on or to connect to")
    doc = {"mode": "peer", "scouting": {"multicast": {"enabled": False}}}
    if listen:
        doc["listen"] = {"endpoints": list(listen)}
    if connect:
        doc["connect"] = {"endpoints": list(connect)}
    return zenoh.Config.from_json5(json.dumps(doc))


@dataclass
class Mesh:
    """One Zenoh session for a swarm; callbacks run on Zenoh's threads, so keep them short."""

    swarm_id: str
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    counters: MeshCounters = field(default_factory=MeshCounters)

    def __post_init__(self) -> None:
        if not self.swarm_id or "/" in self.swarm_id or "*" in self.swarm_id:
            raise MeshError(f"swarm id must be one key chunk, got {self.swarm_id!r}")
        self._session: zenoh.Session | None = None
        self._declared: list = []
        self._lock = threading.Lock()
        self._agents: set[int] = set()
        """The agents declared here: a batch may carry their states only."""
        self._batches: zenoh.Publisher | None = None
        self._pulled: list[tuple[Any, Callable]] = []

    @property
    def _open_session(self) -> zenoh.Session:
        """The session, for the methods that run only between open() and close()."""
        return cast(zenoh.Session, self._session)

    def open(self) -> None:
        try:
            self._session = zenoh.open(zenoh_config(listen=self.listen, connect=self.connect))
        except zenoh.ZError as e:
            raise MeshError(f"cannot open the Zenoh session: {e}") from e

    def close(self) -> None:
        for d in reversed(self._declared):
            with contextlib.suppress(zenoh.ZError):
                d.undeclare()
        self._declared.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self) -> Mesh:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _key(self, *chunks) -> str:
        return "/".join(["swarm", self.swarm_id, *map(str, chunks)])

    def agent(self, sysid: int) -> AgentEndpoint:
        """Declare agent ``sysid`` (publisher and liveliness token); call the result to publish."""
        pub = self._open_session.declare_publisher(self._key("agents", sysid, "state"))
        self._declared.append(pub)
        self._agents.add(int(sysid))
        endpoint = AgentEndpoint(self, sysid, pub)
        endpoint.join()
        return endpoint

    def publish_states(self, states: list[AgentState]) -> None:
        """The states of agents declared here (:meth:`agent`), in one sample; MeshError for
        a state of an agent that is not (one process cannot speak for another's)."""
        if not states:
            return
        foreign = sorted({s.sysid for s in states} - self._agents)
        if foreign:
            raise MeshError(f"agents {foreign} are not declared here: their states are not ours")
        if self._batches is None:
            zid = str(self._open_session.info.zid())
            self._batches = self._open_session.declare_publisher(self._key("states", zid))
            self._declared.append(self._batches)
        self._batches.put(b"".join(map(encode_state, states)))

    def on_states(self, callback: Callable[[AgentState], None], *, pulled: bool = False):
        """Call ``callback`` with every trusted state of every agent of the swarm, one by
        one or from a batch (returns what :meth:`release` takes).

        ``pulled``: the samples wait in Zenoh's queue, and ``callback`` runs on the
        caller's thread when it calls :meth:`pull_states` (the control loop, before it
        folds them). A callback on Zenoh's threads takes the GIL from the loop for every
        sample: with two processes of 200 agents each, half the machine's time went to
        the kernel and neither loop kept up.
        """

        def receive(sample) -> None:
            sysid = _sysid_from_key(str(sample.key_expr))
            payload = sample.payload.to_bytes()
            state = "bad_key" if sysid is None else decode_or_fault(payload, sysid)
            with self._lock:
                if isinstance(state, str):
                    self.counters.dropped[state] += 1
                    return
                self.counters.received += 1
            callback(state)

        def receive_batch(sample) -> None:
            payload = sample.payload.to_bytes()
            size = STATE_LAYOUT.size
            if not payload or len(payload) % size:
                with self._lock:
                    self.counters.dropped["bad_size"] += 1
                return
            states = [
                decode_or_fault(payload[i : i + size], None) for i in range(0, len(payload), size)
            ]
            good = [s for s in states if isinstance(s, AgentState)]
            with self._lock:
                for fault in states:
                    if isinstance(fault, str):
                        self.counters.dropped[fault] += 1
                self.counters.received += len(good)
            for state in good:
                callback(state)

        session = self._open_session
        one: Any
        many: Any
        if not pulled:
            one = session.declare_subscriber(self._key("agents", "*", "state"), receive)
            many = session.declare_subscriber(self._key("states", "*"), receive_batch)
        else:
            queue = zenoh.handlers.FifoChannel
            one = session.declare_subscriber(self._key("agents", "*", "state"), queue(PULL_QUEUE))
            many = session.declare_subscriber(self._key("states", "*"), queue(PULL_QUEUE))
            self._pulled += [(one, receive), (many, receive_batch)]
        self._declared += [one, many]
        return _Both(one, many)

    def pull_states(self) -> int:
        """Run the callbacks of the ``pulled`` subscriptions on every sample waiting; how
        many samples there were."""
        n = 0
        for sub, receive in list(self._pulled):
            while (sample := sub.try_recv()) is not None:
                receive(sample)
                n += 1
        return n

    def on_liveliness(self, callback: Callable[[int, bool], None]):
        """Call ``callback(sysid, alive)`` as agents appear and go (history included)."""

        def receive(sample) -> None:
            sysid = _sysid_from_key(str(sample.key_expr))
            if sysid is not None:
                callback(sysid, sample.kind == zenoh.SampleKind.PUT)

        sub = self._open_session.liveliness().declare_subscriber(
            self._key("agents", "*"), receive, history=True
        )
        self._declared.append(sub)
        return sub

    def worker(self, index: int):
        """Declare this process worker ``index`` of the ground station (a liveliness token,
        withdrawn by :meth:`release` or when the process dies)."""
        token = self._open_session.liveliness().declare_token(self._key("workers", int(index)))
        self._declared.append(token)
        return token

    def on_workers(self, callback: Callable[[int, bool], None]):
        """Call ``callback(index, alive)`` as the ground station's workers appear and go."""

        def receive(sample) -> None:
            parts = str(sample.key_expr).split("/")
            if len(parts) == 4 and parts[2] == "workers" and parts[3].isdigit():
                callback(int(parts[3]), sample.kind == zenoh.SampleKind.PUT)

        sub = self._open_session.liveliness().declare_subscriber(
            self._key("workers", "*"), receive, history=True
        )
        self._declared.append(sub)
        return sub

    def publish_worker_status(self, index: int, status: dict) -> None:
        """Worker ``index`` tells the central part where its vehicles are (JSON)."""
        self._open_session.put(self._key("workers", int(index), "status"), json.dumps(status))

    def on_worker_status(self, callback: Callable[[int, dict], None]):
        """Call ``callback(index, status)`` with every worker's status as it comes."""

        def receive(sample) -> None:
            parts = str(sample.key_expr).split("/")
            try:
                index, status = int(parts[3]), json.loads(sample.payload.to_bytes())
            except (IndexError, ValueError):
                with self._lock:
                    self.counters.dropped["bad_mission"] += 1
                return
            if isinstance(status, dict):
                callback(index, status)

        sub = self._open_session.declare_subscriber(self._key("workers", "*", "status"), receive)
        self._declared.append(sub)
        return sub

    def publish_mission(self, mission: dict) -> None:
        """The central part's one message: goal, parameters, obstacles (JSON)."""
        self._open_session.put(self._key("mission"), json.dumps(mission))

    def on_mission(self, callback: Callable[[dict], None]):
        def receive(sample) -> None:
            try:
                mission = json.loads(sample.payload.to_bytes())
            except ValueError:
                with self._lock:
                    self.counters.dropped["bad_mission"] += 1
                return
            callback(mission)

        sub = self._open_session.declare_subscriber(self._key("mission"), receive)
        self._declared.append(sub)
        return sub

    def release(self, declared) -> None:
        """Undeclare what an ``on_*`` call or an agent declared (a finished mission's)."""
        if isinstance(declared, _Both):
            for part in declared:
                self.release(part)
            return
        self._pulled = [(sub, fn) for sub, fn in self._pulled if sub is not declared]
        if declared in self._declared:
            self._declared.remove(declared)
            with contextlib.suppress(zenoh.ZError):
                declared.undeclare()


class _Both(tuple):
    """The two subscriptions of :meth:`Mesh.on_states` (one agent's key, batches), released
    together."""

    __slots__ = ()

    def __new__(cls, one, many):
        return super().__new__(cls, (one, many))


class AgentEndpoint:
    """One agent's place on the mesh: its state publisher and its liveliness token."""

    def __init__(self, mesh: Mesh, sysid: int, publisher) -> None:
        self.mesh, self.sysid, self._pub = mesh, sysid, publisher
        self._token: zenoh.LivelinessToken | None = None

    def __call__(self, state: AgentState) -> None:
        if state.sysid != self.sysid:
            raise MeshError(f"agent {self.sysid} cannot publish the state of {state.sysid}")
        self._pub.put(encode_state(state))

    def join(self) -> None:
        """Declare the liveliness token (the others see the agent appear)."""
        if self._token is None:
            self._token = self.mesh._open_session.liveliness().declare_token(
                self.mesh._key("agents", self.sysid)
            )
            self.mesh._declared.append(self._token)

    def leave(self) -> None:
        """Withdraw the token (the others forget the agent at once): its vehicle is lost."""
        if self._token is not None:
            self.mesh.release(self._token)
            self._token = None

    def close(self) -> None:
        """The agent's mission is over: withdraw the token and the publisher."""
        self.leave()
        self.mesh.release(self._pub)
        self.mesh._agents.discard(self.sysid)
