"""The Zenoh mesh over loopback TCP: states, liveliness, what is dropped, and range on receipt."""

import itertools
import math
import threading

import pytest
from helpers import free_tcp_port, poll_until, wait_until

from gcs.mesh import (
    NO_CENTRE,
    STATE_LAYOUT_V1,
    AgentState,
    Mesh,
    MeshError,
    decode_state,
    encode_state,
)

WAIT_S = 10.0


class Inbox:
    """Thread-safe collection that a test can wait on (Zenoh calls back on its threads)."""

    def __init__(self) -> None:
        self.items = []
        self._lock = threading.Lock()

    def add(self, *item) -> None:
        with self._lock:
            self.items.append(item if len(item) > 1 else item[0])

    def wait(self, predicate, what: str):
        def holds():
            with self._lock:
                return predicate(self.items)

        if not poll_until(holds, WAIT_S):
            with self._lock:
                raise AssertionError(f"timed out waiting for {what}: {self.items[-5:]}")


@pytest.fixture
def meshes():
    port = free_tcp_port()
    a = Mesh("s1", listen=[f"tcp/127.0.0.1:{port}"])
    b = Mesh("s1", connect=[f"tcp/127.0.0.1:{port}"])
    a.open()
    b.open()
    try:
        yield a, b
    finally:
        b.close()
        a.close()


def test_state_layout_round_trips_and_refuses_what_it_must():
    s = AgentState(7, 12.5, (1.0, 2.0, 3.0), (0.1, -0.2, 0.3))
    payload = encode_state(s)
    assert len(payload) == 82
    assert decode_state(payload, 7) == s
    assert decode_state(payload, 7).centre_enu_m is NO_CENTRE  # sent without an estimate
    assert decode_state(payload, 8) is None  # the key says another agent
    assert decode_state(payload[:-1], 7) is None
    assert decode_state(encode_state(AgentState(7, 1.0, (math.nan, 0, 0), (0, 0, 0))), 7) is None
    with pytest.raises(MeshError):
        Mesh("a/b")


def test_state_carries_the_centre_estimate_and_the_old_layout_still_decodes():
    s = AgentState(7, 12.5, (1.0, 2.0, 3.0), (0.1, -0.2, 0.3), (150.0, -30.0, 10.0))
    assert decode_state(encode_state(s), 7) == s
    old = STATE_LAYOUT_V1.pack(7, 12.5, 1.0, 2.0, 3.0, 0.1, -0.2, 0.3)  # a 58-byte sender
    assert len(old) == 58
    back = decode_state(old, 7)
    assert back == AgentState(7, 12.5, (1.0, 2.0, 3.0), (0.1, -0.2, 0.3))
    assert back.centre_enu_m is NO_CENTRE
    assert decode_state(old, 8) is None
    for bad in ((math.nan, 0.0, 0.0), (math.inf, 0.0, 0.0), (0.0, 0.0, -math.inf)):
        assert decode_state(encode_state(AgentState(7, 1.0, (0, 0, 0), (0, 0, 0), bad)), 7) is None


@pytest.mark.e2e
def test_states_and_liveliness_cross_the_mesh(meshes):
    a, b = meshes
    states, alive = Inbox(), Inbox()
    b.on_states(states.add)
    b.on_liveliness(alive.add)
    publish = a.agent(3)
    alive.wait(lambda xs: (3, True) in xs, "agent 3 alive")
    ticks = itertools.count()
    wait_until(  # the subscription may take a moment: publish until a state arrives
        lambda: states.items,
        WAIT_S,
        "a state",
        step_s=0.02,
        poke=lambda: publish(AgentState(3, 0.05 * next(ticks), (1.0, 2.0, 3.0), (0.0, 0.0, 0.0))),
    )
    assert states.items[0].sysid == 3
    assert states.items[0].pos_enu_m == (1.0, 2.0, 3.0)
    with pytest.raises(MeshError):
        publish(AgentState(4, 0.0, (0, 0, 0), (0, 0, 0)))  # an agent speaks only for itself
    publish.leave()  # its vehicle was lost: the others are told at once
    alive.wait(lambda xs: (3, False) in xs, "agent 3 withdrawn")
    publish.join()
    alive.wait(lambda xs: xs.count((3, True)) == 2, "agent 3 back")
    a.close()
    alive.wait(lambda xs: xs.count((3, False)) == 2, "agent 3 gone with its session")


@pytest.mark.e2e
def test_malformed_and_spoofed_states_are_dropped_and_counted(meshes):
    a, b = meshes
    states = Inbox()
    b.on_states(states.add)
    good = encode_state(AgentState(5, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    session = a._session

    def send_bad() -> None:
        session.put("swarm/s1/agents/5/state", b"garbage")
        session.put("swarm/s1/agents/6/state", good)  # sysid 5 under agent 6's key
        session.put("swarm/s1/agents/x/state", good)

    wait_until(
        lambda: b.counters.dropped_malformed >= 3,
        WAIT_S,
        "three malformed states dropped",
        step_s=0.02,
        poke=send_bad,
    )
    session.put("swarm/s1/agents/5/state", good)
    states.wait(lambda xs: len(xs) >= 1, "the one good state")
    assert {s.sysid for s in states.items} == {5}


def test_a_process_sends_its_agents_states_in_one_sample_and_only_theirs(meshes):
    a, b = meshes
    states = Inbox()
    b.on_states(states.add)
    a.agent(3)
    a.agent(4)
    batch = [AgentState(k, 1.0, (float(k), 0.0, 10.0), (0.0, 0.0, 0.0)) for k in (3, 4)]
    wait_until(
        lambda: {s.sysid for s in states.items} == {3, 4},
        WAIT_S,
        "both states of the batch",
        step_s=0.02,
        poke=lambda: a.publish_states(batch),
    )
    assert states.items[0].pos_enu_m == (3.0, 0.0, 10.0)
    with pytest.raises(MeshError, match=r"agents \[9\] are not declared here"):
        a.publish_states([*batch, AgentState(9, 1.0, (0, 0, 0), (0, 0, 0))])


@pytest.mark.e2e
def test_a_batch_drops_its_bad_states_and_keeps_the_good_ones(meshes):
    a, b = meshes
    states = Inbox()
    b.on_states(states.add)
    good = encode_state(AgentState(5, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    nan = encode_state(AgentState(6, math.nan, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    session = a._session

    def send() -> None:
        session.put("swarm/s1/states/x", good[:-1])  # not whole states: the sample goes
        session.put("swarm/s1/states/x", nan + good)  # one bad, one good

    wait_until(
        lambda: states.items and b.counters.dropped["non_finite"] >= 1,
        WAIT_S,
        "the good state of the batch, its bad one dropped",
        step_s=0.02,
        poke=send,
    )
    assert b.counters.dropped["bad_size"] >= 1
    assert {s.sysid for s in states.items} == {5}


def test_pulled_states_wait_for_the_loop_and_run_on_its_thread(meshes):
    a, b = meshes
    seen = []
    b.on_states(lambda s: seen.append((s.sysid, threading.get_ident())), pulled=True)
    a.agent(3)
    state = AgentState(3, 1.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0))
    wait_until(
        lambda: b.pull_states() and seen,
        WAIT_S,
        "a pulled state",
        step_s=0.02,
        poke=lambda: a.publish_states([state]),
    )
    assert seen[0] == (3, threading.get_ident())  # the callback ran here, not on Zenoh's
