"""What the agents of one process heard over the mesh: the paper's section V sensing model.

:class:`Heard` holds, for every local (receiving) agent, the last state it
accepted from every other agent, as arrays (rows are receivers, columns are
senders), so one received state updates every local agent in one vectorised
step instead of one Python call per agent: at 100 agents and 20 Hz that is
2,000 states a second, not 200,000 range checks.

The model, applied on receipt in the receiver's clock:

- range: a state from farther than ``comm_range_m`` from the receiver's own
  position is dropped, and the receiver forgets that sender (out of range is
  out of contact);
- loss: each state reaches each receiver with probability ``1 - loss``
  (independent draws, seeded, so a run can be repeated);
- latency: a state is delivered ``latency_s`` (plus a uniform jitter up to
  ``jitter_s``) after it was received;
- order: a state older (by its sender's stamp) than the one held is dropped;
- staleness: a sender not heard for ``stale_s`` is no longer a neighbour, and
  a sender whose liveliness token went is forgotten at once.

The k-nearest filter belongs to the swarm law (``SensingParams.k_nearest``,
applied by :func:`swarm_core.agent_command`). Times are the caller's clock in
seconds (the mission clock, which follows vehicle time); nothing here reads a
clock or a socket.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from gcs.errors import GcsError
from gcs.mesh import AgentState


class SensingError(GcsError, ValueError):
    """A sensing-model setting is out of its range; the message names it."""


@dataclass(frozen=True, slots=True)
class LinkModel:
    """How the mesh delivers states, beyond the communication range."""

    latency_s: float = 0.0
    """Delay added to every state, s (>= 0)."""
    jitter_s: float = 0.0
    """Extra delay, uniform in [0, jitter_s], s (>= 0); reorders states when large."""
    loss: float = 0.0
    """Probability that a state does not reach a receiver, in [0, 1)."""
    stale_s: float = 1.0
    """A sender not heard for this long is no longer a neighbour, s (> 0)."""
    seed: int = 0
    """Seed of the loss and jitter draws."""

    def __post_init__(self) -> None:
        for name in ("latency_s", "jitter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise SensingError(f"LinkModel.{name} must be a finite number >= 0, got {value}")
        if not (math.isfinite(self.loss) and 0.0 <= self.loss < 1.0):
            raise SensingError(f"LinkModel.loss must be in [0, 1), got {self.loss}")
        if not (math.isfinite(self.stale_s) and self.stale_s > 0):
            raise SensingError(f"LinkModel.stale_s must be > 0, got {self.stale_s}")


@dataclass
class SensingCounters:
    delivered: int = 0
    """(state, receiver) pairs accepted."""
    dropped_out_of_range: int = 0
    dropped_lost: int = 0
    """(state, receiver) pairs lost by the loss model."""
    dropped_reordered: int = 0
    """(state, receiver) pairs older than the state already held (overtaken in transit)."""


@dataclass(frozen=True, slots=True)
class Received:
    """What R receivers hold fresh, packed as :meth:`Heard.received` packs it.

    Row r is receiver r; its fresh senders fill the first columns, in the
    tables' column order, up to K (the most any row holds). Entries where
    ``mask`` is False are padding: ignore them (they may hold old values or NaN).
    """

    senders: np.ndarray
    """Sender sysids, (R, K), int."""
    pos_enu_m: np.ndarray
    """Each sender's position, mission frame ENU, (R, K, 3), m."""
    vel_enu_mps: np.ndarray
    """Each sender's velocity, mission frame ENU, (R, K, 3), m/s."""
    centre_enu_m: np.ndarray
    """Each sender's estimate of the swarm centre, ENU, (R, K, 3), m; NaN if it sent none."""
    age_s: np.ndarray
    """Age of each state, (R, K), s: the time since it was delivered, in the receiver's own
    clock, plus the link model's latency and jitter (the part it spent in the model)."""
    mask: np.ndarray
    """Which entries hold a fresh state, (R, K), bool."""
    stamp_s: np.ndarray | None = None
    """Each state's own stamp (the sender's mission time), (R, K), s: exact ages against
    the receiver's clock only where the two share one (agents of one process)."""


class Heard:
    """The neighbour tables of every local agent, as arrays."""

    def __init__(self, *, comm_range_m: float | None, model: LinkModel | None = None) -> None:
        if comm_range_m is not None and not (math.isfinite(comm_range_m) and comm_range_m > 0):
            raise SensingError(f"comm_range_m must be > 0 or None, got {comm_range_m}")
        self.comm_range_m = comm_range_m
        self.model = model or LinkModel()
        self.counters = SensingCounters()
        self._rng = np.random.default_rng(self.model.seed)
        self._row: dict[int, int] = {}
        self._col: dict[int, int] = {}
        self._senders = np.zeros(0, dtype=np.int64)
        self._receivers = np.zeros(0, dtype=np.int64)
        self._own = np.zeros((0, 3))
        self._pos = np.zeros((0, 0, 3))
        self._vel = np.zeros((0, 0, 3))
        self._centre = np.zeros((0, 0, 3))
        self._when = np.zeros((0, 0))
        self._stamp = np.zeros((0, 0))
        self._pending: list[tuple[float, int, AgentState]] = []
        self._seq = 0

    # ------------------------------------------------------------ membership

    def add_receiver(self, sysid: int) -> None:
        """A local agent starts listening (idempotent)."""
        if sysid in self._row:
            return
        self._row[sysid] = len(self._receivers)
        self._receivers = np.append(self._receivers, sysid)
        self._own = np.vstack([self._own, np.full((1, 3), np.nan)])
        cols = self._pos.shape[1]
        self._pos = np.concatenate([self._pos, np.full((1, cols, 3), np.nan)])
        self._vel = np.concatenate([self._vel, np.full((1, cols, 3), np.nan)])
        self._centre = np.concatenate([self._centre, np.full((1, cols, 3), np.nan)])
        self._when = np.concatenate([self._when, np.full((1, cols), -np.inf)])
        self._stamp = np.concatenate([self._stamp, np.full((1, cols), -np.inf)])

    def _col_of(self, sysid: int) -> int:
        col = self._col.get(sysid)
        if col is None:
            col = self._col[sysid] = len(self._senders)
            self._senders = np.append(self._senders, sysid)
            rows = self._pos.shape[0]
            self._pos = np.concatenate([self._pos, np.full((rows, 1, 3), np.nan)], axis=1)
            self._vel = np.concatenate([self._vel, np.full((rows, 1, 3), np.nan)], axis=1)
            self._centre = np.concatenate([self._centre, np.full((rows, 1, 3), np.nan)], axis=1)
            self._when = np.concatenate([self._when, np.full((rows, 1), -np.inf)], axis=1)
            self._stamp = np.concatenate([self._stamp, np.full((rows, 1), -np.inf)], axis=1)
        return col

    def set_own(self, sysid: int, pos_enu_m) -> None:
        """A local agent's own position (from its vehicle), where range is measured from."""
        self._own[self._row[sysid]] = pos_enu_m

    def forget(self, sysid: int) -> None:
        """Sender ``sysid`` is gone (its liveliness token went): every receiver drops it."""
        col = self._col.get(sysid)
        if col is not None:
            self._when[:, col] = -np.inf

    # ------------------------------------------------------------ receipt

    def receive(self, state: AgentState, now_s: float) -> None:
        """A state arrived from the mesh at ``now_s``; delivered now or after the latency."""
        m = self.model
        delay = m.latency_s + (m.jitter_s * float(self._rng.random()) if m.jitter_s else 0.0)
        if delay == 0.0:
            self._deliver(state, now_s)
            return
        heapq.heappush(self._pending, (now_s + delay, self._seq, state))
        self._seq += 1

    def receive_many(self, states: list[AgentState], now_s: float) -> None:
        """States that arrived together, as :meth:`receive` one by one would take them.

        Without latency every state is delivered at once, so a batch is delivered
        as arrays (receivers x states) in one step: the ground station's mesh
        traffic grows as N per tick, and one numpy call per state was a sixth of
        its time at 400 vehicles. The result is the same as one by one, draw for
        draw of the loss model: a batch is cut into runs without a repeated sender,
        taken in order.
        """
        m = self.model
        if m.latency_s or m.jitter_s or len(states) < 2:
            for state in states:
                self.receive(state, now_s)
            return
        start = 0
        while start < len(states):
            seen, end = set(), start
            while end < len(states) and states[end].sysid not in seen:
                seen.add(states[end].sysid)
                end += 1
            self._deliver_run(states[start:end], now_s)
            start = end

    def _deliver_run(self, states: list[AgentState], now_s: float) -> None:
        cols = np.array([self._col_of(st.sysid) for st in states], dtype=np.intp)
        if not len(self._receivers):
            return
        sysids = np.array([st.sysid for st in states], dtype=np.int64)
        p = np.array([st.pos_enu_m for st in states], dtype=float)  # (S, 3)
        t = np.array([st.t_s for st in states], dtype=float)
        others = self._receivers[:, None] != sysids[None, :]  # (R, S)
        if self.comm_range_m is None:
            near = others
        else:
            diff = self._own[:, None, :] - p[None, :, :]
            d2 = np.einsum("rsk,rsk->rs", diff, diff)
            near = others & (d2 <= self.comm_range_m**2)  # NaN (own unknown yet) is not near
            far = others & ~near
            self.counters.dropped_out_of_range += int(far.sum())
            # Only what was held is forgotten: most pairs of a big swarm are far, and were.
            r, k = np.nonzero(far & np.isfinite(self._when[:, cols]))
            self._when[r, cols[k]] = -np.inf
        if self.model.loss:
            # State-major draws, as one receive() after another would make them.
            kept = (self._rng.random((len(states), len(self._receivers))) >= self.model.loss).T
            self.counters.dropped_lost += int((near & ~kept).sum())
            near &= kept
        r, k = np.nonzero(near)  # a few per state: the rest is done on these pairs only
        c = cols[k]
        older = (self._stamp[r, c] > t[k]) & np.isfinite(self._when[r, c])
        self.counters.dropped_reordered += int(older.sum())
        r, k, c = r[~older], k[~older], c[~older]
        self._pos[r, c] = p[k]
        self._vel[r, c] = np.array([st.vel_enu_mps for st in states], dtype=float)[k]
        self._centre[r, c] = np.array([st.centre_enu_m for st in states], dtype=float)[k]
        self._when[r, c] = now_s
        self._stamp[r, c] = t[k]
        self.counters.delivered += len(r)

    def advance(self, now_s: float) -> None:
        """Deliver every delayed state that is due by ``now_s``."""
        while self._pending and self._pending[0][0] <= now_s:
            due, _, state = heapq.heappop(self._pending)
            self._deliver(state, due)

    def _deliver(self, state: AgentState, now_s: float) -> None:
        self._deliver_run([state], now_s)

    # ------------------------------------------------------------ reading

    def neighbours(self, sysid: int, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The senders ``sysid`` holds fresh states of: (sysids (K,), positions (K, 3))."""
        row = self._row[sysid]
        fresh = now_s - self._when[row] <= self.model.stale_s
        return self._senders[fresh], self._pos[row, fresh]

    def received(self, sysids, now_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For receivers ``sysids`` (R), what each holds fresh, as arrays for the batched law.

        Returns (sender ids (R, K), positions (R, K, 3), received mask (R, K)):
        each row's fresh senders packed into the first columns, in the tables'
        column order (the law breaks k-nearest ties by column, so the order is
        kept), K the most any row holds. Packed, the batched law works on the
        handful each agent hears rather than on every agent of the swarm: with a
        column per agent it cost 78 ms for 1000 agents in range mode, 1.5 ms packed.
        """
        rows = np.array([self._row[s] for s in sysids], dtype=np.intp)
        fresh = now_s - self._when[rows] <= self.model.stale_s  # (R, C)
        k = int(fresh.sum(axis=1).max()) if fresh.size else 0
        order = np.argsort(~fresh, axis=1, kind="stable")[:, :k]  # fresh first, by column
        mask = np.take_along_axis(fresh, order, axis=1)
        return self._senders[order], self._pos[rows[:, None], order], mask

    def received_states(self, sysids, now_s: float) -> Received:
        """As :meth:`received`, with each sender's velocity, centre estimate and age beside.

        The same packing (same senders, same columns, same mask) as
        :meth:`received`. ``age_s`` is measured in the receiver's clock (time since
        delivery, plus the modelled latency and jitter at most), never against the
        sender's stamp: two ground-station processes keep mission clocks that may differ
        by seconds (each aligns to its own vehicles), and the safety filter inflates a
        neighbour by its age. A real network's transit (milliseconds on a LAN) is not in it.
        """
        rows = np.array([self._row[s] for s in sysids], dtype=np.intp)
        fresh = now_s - self._when[rows] <= self.model.stale_s  # (R, C)
        k = int(fresh.sum(axis=1).max()) if fresh.size else 0
        order = np.argsort(~fresh, axis=1, kind="stable")[:, :k]  # fresh first, by column
        at = (rows[:, None], order)
        return Received(
            senders=self._senders[order],
            pos_enu_m=self._pos[at],
            vel_enu_mps=self._vel[at],
            centre_enu_m=self._centre[at],
            age_s=now_s - self._when[at] + self.model.latency_s + self.model.jitter_s,
            mask=np.take_along_axis(fresh, order, axis=1),
            stamp_s=self._stamp[at],
        )
