"""Heard.received_states: each sender's velocity, centre estimate and age beside its position."""

import math

import numpy as np
import pytest

from gcs.mesh import AgentState
from gcs.sensing import Heard, LinkModel, Received


def _state(sysid, pos, t=0.0, vel=(0.0, 0.0, 0.0), centre=(math.nan,) * 3):
    return AgentState(sysid, t, tuple(map(float, pos)), tuple(map(float, vel)), tuple(centre))


def _swarm(n, rng, *, comm_range_m=25.0, loss=0.0):
    heard = Heard(comm_range_m=comm_range_m, model=LinkModel(loss=loss, seed=3))
    pos = rng.uniform(-30, 30, (n, 3))
    vel = rng.normal(0, 2, (n, 3))
    centre = rng.normal(0, 5, (n, 3))
    for i in range(1, n + 1):
        heard.add_receiver(i)
        heard.set_own(i, pos[i - 1])
    return heard, pos, vel, centre


def test_received_states_packs_like_received_and_carries_velocity_centre_and_age():
    rng = np.random.default_rng(7)
    for trial in range(10):
        heard, pos, vel, centre = _swarm(15, rng, loss=0.2 * (trial % 2))
        stamps = rng.uniform(0.0, 0.5, 15)
        states = [
            _state(i + 1, pos[i], stamps[i], vel[i], centre[i] if i % 3 else (math.nan,) * 3)
            for i in range(15)
        ]
        heard.receive_many(states, 1.0)
        ids = [3, 1, 12, 7]
        got = heard.received_states(ids, 1.2)
        assert isinstance(got, Received)
        senders, p, mask = heard.received(ids, 1.2)
        assert np.array_equal(got.senders, senders)
        assert np.array_equal(got.mask, mask)
        assert np.array_equal(got.pos_enu_m[mask], p[mask])
        r, k = got.senders.shape
        assert got.pos_enu_m.shape == got.vel_enu_mps.shape == got.centre_enu_m.shape == (r, k, 3)
        assert got.age_s.shape == (r, k)
        for row in range(r):
            for col in np.flatnonzero(got.mask[row]):
                j = got.senders[row, col] - 1
                assert np.array_equal(got.vel_enu_mps[row, col], vel[j])
                # In the receiver's clock: delivered at 1.0, read at 1.2 (not the stamp).
                assert got.age_s[row, col] == pytest.approx(1.2 - 1.0)
                if j % 3:
                    assert np.array_equal(got.centre_enu_m[row, col], centre[j])
                else:
                    assert np.isnan(got.centre_enu_m[row, col]).all()


def test_one_by_one_and_batched_receipt_store_the_same_states():
    rng = np.random.default_rng(8)
    a, pos, vel, centre = _swarm(12, rng, loss=0.3)
    b = Heard(comm_range_m=25.0, model=LinkModel(loss=0.3, seed=3))
    for i in range(1, 13):
        b.add_receiver(i)
        b.set_own(i, pos[i - 1])
    states = [_state(i + 1, pos[i], 0.1, vel[i], centre[i]) for i in range(12)]
    a.receive_many(states, 0.2)
    for st in states:
        b.receive(st, 0.2)
    ids = list(range(1, 13))
    x, y = a.received_states(ids, 0.3), b.received_states(ids, 0.3)
    assert np.array_equal(x.mask, y.mask)
    m = x.mask
    for name in ("senders", "age_s"):
        assert np.array_equal(getattr(x, name)[m], getattr(y, name)[m])
    for name in ("pos_enu_m", "vel_enu_mps", "centre_enu_m"):
        assert np.array_equal(getattr(x, name)[m], getattr(y, name)[m])


def test_the_newest_state_wins_and_stale_or_forgotten_senders_are_masked():
    heard = Heard(comm_range_m=None, model=LinkModel(stale_s=1.0))
    heard.add_receiver(1)
    heard.receive(_state(2, (1, 0, 0), 2.0, (1, 0, 0), (5, 5, 5)), 2.0)
    heard.receive(_state(2, (9, 0, 0), 1.0, (9, 0, 0), (9, 9, 9)), 2.1)  # older: dropped
    heard.receive(_state(3, (0, 1, 0), 2.0), 2.0)
    got = heard.received_states([1], 2.5)
    assert got.senders[got.mask].tolist() == [2, 3]
    assert got.vel_enu_mps[0, 0].tolist() == [1.0, 0.0, 0.0]
    assert got.centre_enu_m[0, 0].tolist() == [5.0, 5.0, 5.0]
    assert got.age_s[0].tolist() == pytest.approx([0.5, 0.5])
    heard.forget(3)
    got = heard.received_states([1], 2.5)
    assert got.senders[got.mask].tolist() == [2]
    assert not heard.received_states([1], 3.5).mask.any()  # stale


def test_senders_and_receivers_that_join_later_get_rows_and_columns():
    heard = Heard(comm_range_m=None)
    heard.add_receiver(1)
    heard.receive(_state(2, (1, 0, 0), 0.0, (2, 0, 0), (3, 0, 0)), 0.0)
    heard.add_receiver(4)
    heard.receive(_state(5, (0, 1, 0), 0.0, (0, 2, 0), (0, 3, 0)), 0.1)
    got = heard.received_states([1, 4], 0.1)
    assert got.senders.shape == (2, 2)
    assert got.senders[0][got.mask[0]].tolist() == [2, 5]
    assert got.senders[1][got.mask[1]].tolist() == [5]  # 4 was not listening when 2 spoke
    assert got.centre_enu_m[1, 0].tolist() == [0.0, 3.0, 0.0]
    assert got.vel_enu_mps[0, 0].tolist() == [2.0, 0.0, 0.0]


def test_nobody_heard_gives_empty_columns():
    heard = Heard(comm_range_m=10.0)
    heard.add_receiver(1)
    got = heard.received_states([1], 0.0)
    assert got.senders.shape == (1, 0)
    assert got.pos_enu_m.shape == got.centre_enu_m.shape == (1, 0, 3)
    assert got.age_s.shape == got.mask.shape == (1, 0)
