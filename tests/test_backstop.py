"""The vehicles' own backstop (GUID_TIMEOUT, COM_OF_LOSS_T): chosen from the mission, set
before the swarm flies, put back when it ends; a vehicle that refuses still flies.

The rule and the PARAM request-reply are tested without sockets (a station stub,
gcs.fakes.FakeStation); the last test flies case II against our SITL over UDP and
reads GUID_TIMEOUT from a vehicle through a second client, during and after.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import socket
import threading
import time

import pytest
from flights import scenario_mission, start_fleet, wait_vehicles
from helpers import tcp_endpoint
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_client import free_ports, stop

from gcs.fakes import FakeMesh, FakeStation
from gcs.mavlink.fleet import VehicleRecord
from gcs.mavlink.params import REAL32, ParamError, PendingParam, param_name, param_set
from gcs.mission import MissionState
from gcs.mission.backstop import (
    FLOOR_S,
    LIMITS,
    PX4_FLOOR_S,
    backstop_s,
    density_s,
    link_need_s,
    top_speed_mps,
)
from scenarios import load_scenario
from swarm_core import SwarmParams
from swarm_core.params import PotentialParams, SafetyParams, SaturationParams
from swarm_mavlink.wire import new_parser, parse_datagram

# ------------------------------------------------------------------ the rule


def test_the_default_lattice_and_case2_need_the_floor():
    lattice, case2 = SwarmParams(), load_scenario("case2").params
    for params in (lattice, case2):
        # delta 9.36 m, separation limit 2 m, every command below 15 m/s (case II's sum
        # is free up to 1000 m/s, but the safety filter caps it at its max_speed_mps).
        assert params.potential.delta_m == pytest.approx(9.3629, abs=1e-3)
        assert top_speed_mps(params) == 15.0
        assert density_s(params) == pytest.approx((9.3629 - 2.0) / 30.0, abs=1e-3)  # 0.245 s
        assert backstop_s(params, "ardupilot", period_s=0.1) == FLOOR_S == 0.5
        # PX4 leaves OFFBOARD when it trips (not a brake): never below its own default.
        assert backstop_s(params, "px4", period_s=0.1) == PX4_FLOOR_S == 1.0


def test_a_sparse_slow_swarm_gets_the_time_its_margin_allows():
    slow = SwarmParams(
        potential=PotentialParams(c=100.0),  # delta 18.73 m
        saturation=SaturationParams(total_max_mps=6.0),
    )
    expected = (slow.potential.delta_m - 2.0) / 12.0  # 1.39 s
    assert density_s(slow) == pytest.approx(expected)
    for autopilot in ("ardupilot", "px4"):
        assert backstop_s(slow, autopilot, period_s=0.1) == pytest.approx(expected, abs=1e-3)


def test_the_backstop_stays_within_what_each_autopilot_documents():
    huge = SwarmParams(
        potential=PotentialParams(c=10_000.0),  # delta 187 m, at 1 m/s: 93 s
        saturation=SaturationParams(total_max_mps=1.0),
    )
    assert backstop_s(huge, "ardupilot", period_s=0.1) == LIMITS["ardupilot"].high_s == 5.0
    assert backstop_s(huge, "px4", period_s=0.1) == LIMITS["px4"].high_s == 60.0


def test_nothing_bounding_the_speed_leaves_only_the_floor():
    free = SwarmParams(
        saturation=SaturationParams(total_max_mps=None), safety=SafetyParams(enabled=False)
    )
    assert top_speed_mps(free) is None
    assert density_s(free) == 0.0
    assert backstop_s(free, "ardupilot", period_s=0.1) == FLOOR_S


def test_a_lossy_link_raises_it_above_the_floor():
    # 20% loss: 9 lost in a row happen once in 2 million setpoints, so 10 periods + jitter.
    assert link_need_s(0.1, 0.2, 0.05) == pytest.approx(1.05)
    assert link_need_s(0.1, 0.0, 0.0) == pytest.approx(0.2)
    assert link_need_s(0.1, 1.0, 0.0) == pytest.approx(3.1)  # capped run
    assert backstop_s(SwarmParams(), "ardupilot", period_s=0.1, loss=0.2, jitter_s=0.05) == (
        pytest.approx(1.05)
    )


def test_a_sped_up_vehicle_clock_scales_the_floor():
    # At --speedup 2 a wall-time stall of 0.5 s is 1 s of the vehicle's clock.
    assert backstop_s(SwarmParams(), "ardupilot", period_s=0.1, clock_rate=2.0) == 1.0
    assert backstop_s(SwarmParams(), "ardupilot", period_s=0.1, clock_rate=20.0) == 5.0


# ------------------------------------------------------------------ the request-reply


class _Station:
    """What PendingParam needs of the station: a clock, send, and the PARAM_VALUEs folded."""

    def __init__(self) -> None:
        self.t_s = 0.0
        self.sent: list = []
        self.values: dict = {}

    def now_s(self) -> float:
        return self.t_s

    def send(self, vehicle, msg) -> None:
        self.sent.append(msg)

    def pop_param(self, link, sysid, name):
        return self.values.pop((link, sysid, name), None)

    def answer(self, value: float, param_type: int = REAL32) -> None:
        self.values[("l", 1, "GUID_TIMEOUT")] = (value, param_type)


def _pending(value=None, retries=3):
    gs, v = _Station(), VehicleRecord(link="l", sysid=1)
    return gs, PendingParam(gs, v, "GUID_TIMEOUT", value, timeout_s=1.0, retries=retries)


def test_param_set_is_a_real32_write_by_name():
    msg = param_set(7, "GUID_TIMEOUT", 0.5)
    parser = new_parser()
    (decoded,), bad = parse_datagram(parser, msg.pack(mav.MAVLink(None, srcSystem=255)))
    assert not bad
    assert decoded.get_type() == "PARAM_SET"
    assert (decoded.target_system, decoded.target_component) == (7, 1)
    assert param_name(decoded.param_id) == "GUID_TIMEOUT"
    assert decoded.param_value == pytest.approx(0.5)
    assert decoded.param_type == mav.MAV_PARAM_TYPE_REAL32
    with pytest.raises(ValueError, match="16"):
        param_set(7, "A_NAME_TOO_LONG_X", 1.0)
    with pytest.raises(ValueError, match="finite"):
        param_set(7, "GUID_TIMEOUT", math.nan)


def test_a_write_is_confirmed_by_its_echo():
    gs, p = _pending(0.5)
    assert gs.sent[0].get_type() == "PARAM_SET"
    assert not p.poll()
    gs.answer(0.5)
    assert p.poll()
    assert p.as_asked
    assert p.value == 0.5
    assert p.attempts == 1


def test_another_value_is_believed_once_said_again():
    gs, p = _pending(0.5)
    gs.answer(3.0)  # late: an answer to an earlier read, say
    assert not p.poll()
    assert len(gs.sent) == 2  # asked again at once
    gs.answer(0.5)
    assert p.poll()
    assert p.as_asked
    gs, p = _pending(0.05)
    gs.answer(0.1)  # clamped
    assert not p.poll()
    gs.answer(0.1)
    assert p.poll()
    assert not p.as_asked
    assert p.value == pytest.approx(0.1)


def test_silence_after_every_try_is_an_error():
    gs, p = _pending(0.5, retries=2)
    for _ in range(2):
        gs.t_s += 1.01
        assert not p.poll()
    gs.t_s += 1.01
    with pytest.raises(ParamError, match="no answer after 3 tries"):
        p.poll()
    assert len(gs.sent) == 3


def test_an_integer_parameter_is_not_written():
    gs, p = _pending(0.5)
    gs.answer(3.0, mav.MAV_PARAM_TYPE_INT32)
    with pytest.raises(ParamError, match="not a REAL32"):
        p.poll()


# ------------------------------------------------------------------ on a mission


def _mission(autopilots=(), **kw):
    s = load_scenario("case2")
    gs = FakeStation(3, home=s.home, autopilots=autopilots)
    mission = scenario_mission(gs, FakeMesh(), gs.vehicles, s, **kw)
    return gs, mission


def _fly(gs, mission, *, until=None):
    """Run it; the vehicles' parameters as they were when it began to fly."""
    at_flying: list[dict] = []

    def seen(state) -> None:
        if state == MissionState.FLYING:
            at_flying.extend(dict(gs.params_of(v)) for v in gs.vehicles)

    mission.state_hooks.append(seen)
    if until is None:
        result = mission.run(timeout_s=120)
    else:
        mission.start(timeout_s=120)
        try:
            while mission.poll():
                gs.pump()
                until(mission)
        finally:
            result = mission.finish()
    gs.pump()  # the station's background writes: answered at the next pump
    return result, at_flying


SPARSE = SwarmParams(
    potential=PotentialParams(c=100.0),  # delta 18.73 m
    saturation=SaturationParams(total_max_mps=6.0),
)
"""A sparse, slow swarm: (18.73 - 2) / 12 = 1.39 s, above both floors."""


def test_the_backstop_is_set_before_flying_and_put_back_at_the_end():
    gs, mission = _mission(autopilots=("ardupilot", "px4", "ardupilot"))
    result, at_flying = _fly(gs, mission)
    assert result.state == "done"
    assert [p.get("GUID_TIMEOUT", p.get("COM_OF_LOSS_T")) for p in at_flying] == [0.5, 1.0, 0.5]
    assert [m.backstop_s for m in mission.members.values()] == [0.5, 1.0, 0.5]
    assert [gs.params_of(v) for v in gs.vehicles] == [
        {"GUID_TIMEOUT": 3.0},
        {"COM_OF_LOSS_T": 1.0},  # its own default already: left alone
        {"GUID_TIMEOUT": 3.0},
    ]


def test_a_px4_backstop_is_set_and_put_back_too():
    gs, mission = _mission(autopilots=("ardupilot", "px4", "ardupilot"), params=SPARSE)

    def abort(m) -> None:  # a swarm this sparse is slow to form: aborted once it flies
        if m.state == MissionState.FLYING:
            m.abort("enough")

    result, at_flying = _fly(gs, mission, until=abort)
    assert result.state == "aborted"
    want = round(density_s(SPARSE), 3)
    assert want == pytest.approx(1.394, abs=1e-3)
    assert [p.get("GUID_TIMEOUT", p.get("COM_OF_LOSS_T")) for p in at_flying] == [want] * 3
    assert [gs.params_of(v) for v in gs.vehicles] == [
        {"GUID_TIMEOUT": 3.0},
        {"COM_OF_LOSS_T": 1.0},
        {"GUID_TIMEOUT": 3.0},
    ]


def test_a_failed_mission_puts_it_back_too():
    gs, mission = _mission()

    def fault(m) -> None:
        if m.state == MissionState.FLYING and m.clock_s > 5.0:
            m.fault = "RuntimeError: boom"

    result, at_flying = _fly(gs, mission, until=fault)
    assert result.state == "failed"
    assert "fail-safe" in result.reason
    assert [p["GUID_TIMEOUT"] for p in at_flying] == [0.5, 0.5, 0.5]
    assert all(gs.params_of(v)["GUID_TIMEOUT"] == 3.0 for v in gs.vehicles)


def test_a_silent_vehicle_flies_with_its_own_value_and_is_named(caplog):
    gs, mission = _mission()
    gs.params_silent.add("GUID_TIMEOUT")  # a missing parameter, or a link that eats it
    with caplog.at_level(logging.WARNING, logger="gcs.mission"):
        result, at_flying = _fly(gs, mission)
    assert result.state == "done"
    assert [p["GUID_TIMEOUT"] for p in at_flying] == [3.0, 3.0, 3.0]
    warned = [r.getMessage() for r in caplog.records if "GUID_TIMEOUT" in r.getMessage()]
    assert len(warned) == 3
    assert "vehicle ('fake:1', 1)" in warned[0]
    assert "its own value" in warned[0]
    assert gs.param_writes == []


def test_a_refusing_vehicle_flies_with_its_own_value(caplog):
    gs, mission = _mission()
    gs.params_read_only.add("GUID_TIMEOUT")  # ArduPilot echoes the old value
    with caplog.at_level(logging.WARNING, logger="gcs.mission"):
        result, _ = _fly(gs, mission)
    assert result.state == "done"
    warned = [r.getMessage() for r in caplog.records if "refused" in r.getMessage()]
    assert len(warned) == 3
    assert "its own 3 s" in warned[0]
    assert gs.param_writes == []  # nothing set, nothing put back
    assert all(m.backstop_own_s is None for m in mission.members.values())


def test_a_clamping_vehicle_flies_with_what_it_holds_and_gets_its_own_back(caplog):
    gs, mission = _mission()
    gs.params_clamp["GUID_TIMEOUT"] = (1.0, 5.0)
    with caplog.at_level(logging.WARNING, logger="gcs.mission"):
        result, at_flying = _fly(gs, mission)
    assert result.state == "done"
    assert [p["GUID_TIMEOUT"] for p in at_flying] == [1.0, 1.0, 1.0]
    assert any("it holds 1 s" in r.getMessage() for r in caplog.records)
    assert all(gs.params_of(v)["GUID_TIMEOUT"] == 3.0 for v in gs.vehicles)


def test_a_mission_without_speed_limits_still_sets_the_floor():
    free = SwarmParams(
        saturation=SaturationParams(total_max_mps=None),
        safety=dataclasses.replace(SafetyParams(), enabled=False),
    )
    gs, mission = _mission(params=free)
    _, at_flying = _fly(gs, mission)
    assert [p["GUID_TIMEOUT"] for p in at_flying] == [FLOOR_S] * 3


# ------------------------------------------------------------------ over UDP


class _Reader:
    """A second MAVLink client on a vehicle's port: reads GUID_TIMEOUT once a second, in a
    thread of its own (the flight loop must never wait for it). It sends no HEARTBEAT."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.dest = ("127.0.0.1", port)
        self.packer = mav.MAVLink(None, srcSystem=250, srcComponent=190)
        self.parser = new_parser()
        self.samples: list[tuple[float, float]] = []  # (monotonic s, value)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        ask = mav.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1)
        next_ask = 0.0
        while not self.stop.is_set():
            if time.monotonic() >= next_ask:
                next_ask = time.monotonic() + 1.0
                self.sock.sendto(ask.pack(self.packer), self.dest)
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            for m in parse_datagram(self.parser, data)[0]:
                if m.get_type() == "PARAM_VALUE" and param_name(m.param_id) == "GUID_TIMEOUT":
                    self.samples.append((time.monotonic(), float(m.param_value)))

    def latest(self) -> float | None:
        return self.samples[-1][1] if self.samples else None

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.sock.close()


@pytest.mark.e2e
def test_case2_over_udp_sets_guid_timeout_while_flying_and_restores_it():
    from gcs.mavlink.station import GroundStation
    from gcs.mesh import Mesh

    s = load_scenario("case2")
    base = free_ports(3)
    proc = start_fleet(base, 3, "--scenario", "case2")
    reader = _Reader(base)  # vehicle 1
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{base}-{base + 2}"]) as gs,
            Mesh("backstop", listen=[tcp_endpoint()]) as mesh,
        ):
            vehicles = wait_vehicles(gs, 3, what="three vehicles with homes")
            gs.wait_for(lambda: reader.latest() == 3.0, timeout_s=10, what="GUID_TIMEOUT read")
            mission = scenario_mission(gs, mesh, vehicles, s)
            when: dict[str, float] = {}  # state -> monotonic s it was entered
            mission.state_hooks.append(lambda state: when.setdefault(state, time.monotonic()))
            result = mission.run(timeout_s=180)  # it puts the values back as it finishes
            ended_s = time.monotonic()
            assert result.state == "done", result.reason
            member = mission.members[vehicles[0].key]
            held = member.backstop_s
            # At --speedup 2 the floor is 1 s of the vehicle's clock (0.5 s of ours).
            assert held is not None
            assert 0.5 <= held <= 1.5, held
            during = [v for t, v in reader.samples if when["flying"] < t < when["done"]]
            assert len(during) >= 5, during
            assert all(v == pytest.approx(held) for v in during), during
            # After the end the station's background write puts 3 s back.
            gs.wait_for(
                lambda: reader.latest() == 3.0 and reader.samples[-1][0] > ended_s,
                timeout_s=15,
                what="GUID_TIMEOUT back to 3 s",
            )
    finally:
        reader.close()
        stop(proc)
