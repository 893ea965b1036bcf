"""The sensing model on receipt: range, loss, latency, staleness, and the agent built on it."""

import numpy as np
import pytest

from gcs.agent import Agents
from gcs.mesh import AgentState
from gcs.sensing import Heard, LinkModel, SensingError
from swarm_core import Goal, ObstacleSet, PotentialParams, SafetyParams, SwarmParams, agent_command
from swarm_core.params import SensingParams


def _state(sysid, pos, t=0.0):
    return AgentState(sysid, t, tuple(map(float, pos)), (0.0, 0.0, 0.0))


def test_every_receiver_keeps_exactly_the_senders_within_range():
    rng = np.random.default_rng(2)
    for _ in range(30):
        pos = rng.uniform(-30, 30, (12, 3))
        heard = Heard(comm_range_m=20.0)
        for i in range(1, 13):
            heard.add_receiver(i)
            heard.set_own(i, pos[i - 1])
        for i in range(1, 13):
            heard.receive(_state(i, pos[i - 1]), 0.0)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        for i in range(1, 13):
            ids, others = heard.neighbours(i, 0.0)
            truth = {j + 1 for j in range(12) if j + 1 != i and d[i - 1, j] <= 20.0}
            assert set(ids.tolist()) == truth
            for sysid, p in zip(ids, others, strict=True):
                assert np.array_equal(p, pos[sysid - 1])


def test_out_of_range_forgets_stale_expires_liveliness_forgets():
    heard = Heard(comm_range_m=10.0, model=LinkModel(stale_s=1.0))
    heard.add_receiver(1)
    heard.set_own(1, (0, 0, 0))
    heard.receive(_state(2, (5, 0, 0)), 0.0)
    assert heard.neighbours(1, 0.5)[0].tolist() == [2]
    assert heard.neighbours(1, 1.5)[0].tolist() == []  # stale
    heard.receive(_state(2, (5, 0, 0)), 2.0)
    heard.receive(_state(2, (15, 0, 0)), 2.1)  # moved out of range: out of contact
    assert heard.neighbours(1, 2.1)[0].tolist() == []
    assert heard.counters.dropped_out_of_range == 1
    heard.receive(_state(2, (5, 0, 0)), 3.0)
    heard.forget(2)
    assert heard.neighbours(1, 3.0)[0].tolist() == []
    heard.receive(_state(1, (0, 0, 0)), 3.0)  # its own echo is not a neighbour
    assert heard.neighbours(1, 3.0)[0].tolist() == []


def test_a_receiver_with_no_position_yet_hears_nobody_in_range_mode():
    heard = Heard(comm_range_m=10.0)
    heard.add_receiver(1)
    heard.receive(_state(2, (1, 0, 0)), 0.0)
    assert heard.neighbours(1, 0.0)[0].tolist() == []


def test_latency_delays_delivery_by_the_receivers_clock():
    heard = Heard(comm_range_m=None, model=LinkModel(latency_s=0.3))
    heard.add_receiver(1)
    heard.receive(_state(2, (1, 0, 0)), 1.0)
    heard.advance(1.29)
    assert heard.neighbours(1, 1.29)[0].tolist() == []
    heard.advance(1.30)
    assert heard.neighbours(1, 1.30)[0].tolist() == [2]


def test_jitter_can_reorder_but_the_newest_delivered_state_is_kept():
    heard = Heard(comm_range_m=None, model=LinkModel(latency_s=0.1, jitter_s=0.5, seed=4))
    heard.add_receiver(1)
    for k in range(20):
        heard.receive(_state(2, (k, 0, 0), t=k * 0.05), k * 0.05)
    heard.advance(10.0)
    ids, others = heard.neighbours(1, 1.6)  # the last one is due by 0.95 + 0.6
    assert ids.tolist() == [2]
    assert others[0, 0] == 19  # the newest by its sender's stamp, whatever the arrival order
    assert heard.counters.dropped_reordered > 0
    assert heard.counters.dropped_reordered + heard.counters.delivered == 20


def test_loss_drops_about_the_asked_fraction_and_is_repeatable():
    def run(seed):
        heard = Heard(comm_range_m=None, model=LinkModel(loss=0.2, seed=seed))
        for i in range(1, 11):
            heard.add_receiver(i)
        for k in range(500):
            heard.receive(_state(k % 10 + 1, (0, 0, 0)), float(k))
        return heard.counters

    c = run(1)
    total = c.delivered + c.dropped_lost
    assert total == 500 * 9
    assert 0.17 < c.dropped_lost / total < 0.23
    assert run(1) == c
    assert run(2) != c


@pytest.mark.parametrize(
    "kwargs",
    [
        {"latency_s": -1.0},
        {"jitter_s": float("nan")},
        {"loss": 1.0},
        {"loss": -0.1},
        {"stale_s": 0.0},
    ],
)
def test_bad_link_model_settings_are_named(kwargs):
    with pytest.raises(SensingError, match=next(iter(kwargs))):
        LinkModel(**kwargs)
    with pytest.raises(SensingError, match="comm_range_m"):
        Heard(comm_range_m=-5.0)


def test_the_agents_command_from_what_each_heard_only():
    # The law alone: agent 5 starts 2 m from sender 4, where the safety filter acts
    # (tested below).
    params = SwarmParams(
        sensing=SensingParams(comm_range_m=20.0, k_nearest=1), safety=SafetyParams(enabled=False)
    )
    goal = Goal(position_enu_m=np.array([50.0, 0.0, 10.0]))
    heard = Heard(comm_range_m=20.0)
    group = Agents(goal=goal, params=params, obstacles=ObstacleSet(), heard=heard)
    sent = []
    a1, a5 = group.add(1, sent.append), group.add(5, sent.append)
    assert a1.command is None
    others = {2: (5.0, 0.0, 10.0), 3: (0.0, 8.0, 10.0), 4: (40.0, 0.0, 10.0)}
    own = np.array([[0.0, 0.0, 10.0], [38.0, 0.0, 10.0]])
    heard.set_own(1, own[0])
    heard.set_own(5, own[1])
    for sysid, p in others.items():
        heard.receive(_state(sysid, p), 0.0)
    cmd = group.step([1, 5], 0.0, own)
    group.publish([1, 5], 0.0, own, np.zeros((2, 3)))
    assert [s.sysid for s in sent] == [1, 5]
    assert sent[0].pos_enu_m == (0.0, 0.0, 10.0)
    assert a1.neighbours == {2, 3}  # 4 is beyond 20 m of agent 1 and was dropped on receipt
    assert a5.neighbours == {4}  # the only sender within 20 m of agent 5
    truth1 = agent_command(own[0], np.array([others[2], others[3]]), goal, params)
    truth5 = agent_command(own[1], np.array([others[4]]), goal, params)
    np.testing.assert_allclose(cmd[0], truth1.vel_cmd_enu_mps[0], rtol=1e-12)
    np.testing.assert_allclose(cmd[1], truth5.vel_cmd_enu_mps[0], rtol=1e-12)
    assert a1.command.n_neighbours[0] == 1  # k_nearest = 1, applied by the law
    np.testing.assert_array_equal(a5.command.vel_cmd_enu_mps[0], cmd[1])


class _Reference:
    """Section V on receipt, written out pair by pair: what Heard's arrays must equal."""

    def __init__(self, comm_range_m, loss, seed, own):
        self.comm, self.loss, self.own = comm_range_m, loss, own
        self.rng = np.random.default_rng(seed)
        self.held = {}  # (receiver, sender) -> (pos, when, stamp)

    def receive(self, st, now):
        draws = self.rng.random(len(self.own)) if self.loss else None
        for r, own in enumerate(self.own, start=1):
            if r == st.sysid:
                continue
            key = (r, st.sysid)
            if self.comm is not None and not np.linalg.norm(own - st.pos_enu_m) <= self.comm:
                self.held.pop(key, None)
                continue
            if draws is not None and draws[r - 1] < self.loss:
                continue
            if key in self.held and self.held[key][2] > st.t_s:
                continue  # overtaken: the newer one is kept
            self.held[key] = (st.pos_enu_m, now, st.t_s)

    def forget(self, sysid):
        self.held = {k: v for k, v in self.held.items() if k[1] != sysid}


@pytest.mark.parametrize("comm_range_m", [None, 15.0])
@pytest.mark.parametrize("loss", [0.0, 0.3])
def test_one_by_one_and_in_batches_the_tables_are_the_pair_by_pair_rules(comm_range_m, loss):
    """receive (one state) and receive_many (the ground station's batches, with repeated and
    out-of-order senders) both give exactly what the rules give pair by pair, draw for draw."""
    rng = np.random.default_rng(5)
    own = rng.uniform(-20, 20, (6, 3))
    model = LinkModel(loss=loss, seed=11)
    one = Heard(comm_range_m=comm_range_m, model=model)
    many = Heard(comm_range_m=comm_range_m, model=model)
    ref = _Reference(comm_range_m, loss, 11, own)
    for h in (one, many):
        for i in range(1, 7):
            h.add_receiver(i)
            h.set_own(i, own[i - 1])
    for tick in range(40):
        senders = rng.integers(1, 10, rng.integers(0, 12))  # 7-9 live elsewhere; repeats
        batch = [
            _state(int(s), rng.uniform(-25, 25, 3), t=tick + float(rng.uniform(-0.5, 0.5)))
            for s in senders
        ]
        for st in batch:
            one.receive(st, float(tick))
            ref.receive(st, float(tick))
        many.receive_many(batch, float(tick))
        if tick % 13 == 5:
            for h in (one, many, ref):
                h.forget(3)
    assert one.counters == many.counters
    assert one.counters.delivered > 0
    for h in (one, many):
        held = {}
        for r, row in h._row.items():
            for s, col in h._col.items():
                if np.isfinite(h._when[row, col]):
                    held[(r, s)] = (tuple(h._pos[row, col]), h._when[row, col], h._stamp[row, col])
        assert held == ref.held


def test_packed_neighbours_give_every_agent_its_own_law_in_a_big_batch():
    """Heard.received packs each row's fresh senders; every row still equals the single-agent
    law on exactly what that agent heard (range and k-nearest included)."""
    rng = np.random.default_rng(9)
    params = SwarmParams(sensing=SensingParams(comm_range_m=20.0, k_nearest=3))
    goal = Goal(position_enu_m=np.array([80.0, 0.0, 10.0]))
    heard = Heard(comm_range_m=20.0)
    group = Agents(goal=goal, params=params, obstacles=ObstacleSet(), heard=heard)
    ids = list(range(1, 31))
    own = rng.uniform(0, 60, (30, 3))
    for i in ids:
        group.add(i, lambda st: None)
        heard.set_own(i, own[i - 1])
    heard.receive_many([_state(i, own[i - 1]) for i in ids], 0.0)
    cmd = group.step(ids, 0.0, own)
    sizes = set()
    for i in ids:
        near = [j for j in ids if j != i and np.linalg.norm(own[j - 1] - own[i - 1]) <= 20.0]
        assert group.agents[i].neighbours == set(near)
        sizes.add(len(near))
        truth = agent_command(own[i - 1], own[np.array(near, dtype=int) - 1], goal, params)
        law = group.agents[i].law_command[0]  # before the safety filter (random starts)
        np.testing.assert_allclose(law, truth.vel_cmd_enu_mps[0], rtol=1e-9, atol=1e-12)
        if not group.last_safety.changed[i - 1]:
            np.testing.assert_array_equal(cmd[i - 1], law)
    assert len(sizes) > 3  # rows of many different lengths were packed together


def test_the_agents_commands_pass_the_safety_filter_with_every_neighbour_heard():
    """k_nearest = 1 hides sender 3 from the law, not from the filter: safety needs all."""
    params = SwarmParams(
        potential=PotentialParams(law="paper"),
        sensing=SensingParams(comm_range_m=20.0, k_nearest=1),
    )
    goal = Goal(position_enu_m=np.array([50.0, 0.0, 10.0]))
    heard = Heard(comm_range_m=20.0)
    group = Agents(goal=goal, params=params, obstacles=ObstacleSet(), heard=heard, dt_s=0.05)
    agent = group.add(1, lambda _state: None)
    own = np.array([[0.0, 0.0, 10.0]])
    heard.set_own(1, own[0])
    heard.receive(_state(2, (-2.2, 0.0, 10.0)), 0.0)  # nearest: the law hears only it
    heard.receive(_state(3, (2.6, 0.0, 10.0)), 0.0)  # in the way, 2.6 m east
    cmd = group.step([1], 0.0, own, np.array([[4.0, 0.0, 0.0]]))
    law = agent.law_command[0]
    assert law[0] > 0  # the law flies east, into sender 3
    assert group.last_safety.changed[0]
    assert cmd[0, 0] < law[0]  # the filter slows the approach
    np.testing.assert_array_equal(agent.command.vel_cmd_enu_mps[0], cmd[0])


def test_the_filter_widens_its_limit_by_the_reported_position_uncertainty():
    """The same approach that passes with an exact fix is slowed with a 1 m one."""
    params = SwarmParams(potential=PotentialParams(law="paper"))
    goal = Goal(position_enu_m=np.array([100.0, 0.0, 10.0]))
    heard = Heard(comm_range_m=None)
    group = Agents(goal=goal, params=params, obstacles=ObstacleSet(), heard=heard, dt_s=0.1)
    group.add(1, lambda _state: None)
    own = np.array([[0.0, 0.0, 10.0]])
    heard.set_own(1, own[0])
    heard.receive(_state(2, (9.0, 0.0, 10.0)), 0.0)
    vel = np.array([[2.0, 0.0, 0.0]])
    exact = group.step([1], 0.0, own, vel, [0.0]).copy()
    assert not group.last_safety.changed[0]
    blurred = group.step([1], 0.0, own, vel, [1.5])
    assert group.last_safety.changed[0]
    assert blurred[0, 0] < exact[0, 0]
