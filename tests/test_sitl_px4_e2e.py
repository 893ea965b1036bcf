"""`swarm sitl --autopilot px4` over loopback UDP with plain pymavlink, as a PX4 client flies it."""

import math
import time

import pytest
from sitl_client import FLIGHT_SPEEDUP, connect, free_ports, hello, start_host, stop, wait

from swarm_mavlink import px4

VEL_ONLY = 0b0000_1111_1100_0111
NAN = float("nan")


@pytest.mark.e2e
def test_a_px4_client_arms_takes_off_flies_offboard_and_lands():
    port = free_ports(1)
    host = start_host(
        *("--autopilot", "px4", "--count", "1", "--base-port", str(port)),
        *("--settle-s", "1", "--speedup", FLIGHT_SPEEDUP),
    )
    c = connect(port)
    mav = c.mav

    def mode_is(custom):
        return lambda m: m.get_srcSystem() == 1 and m.custom_mode == custom

    def stream(vn):
        mav.set_position_target_local_ned_send(
            0, 1, 1, 1, VEL_ONLY, 0, 0, 0, vn, 0, 0, 0, 0, 0, 0, 0
        )

    try:
        hb = wait(c, "HEARTBEAT", lambda m: m.get_srcSystem() == 1, poke=lambda: hello(c))
        assert hb.autopilot == 12
        assert hb.custom_mode == px4.AUTO_LOITER
        wait(
            c,
            "SYS_STATUS",
            lambda m: m.onboard_control_sensors_health & 0x10000000,  # PREARM_CHECK
        )
        mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        assert wait(c, "COMMAND_ACK", lambda a: a.command == 400).result == 0
        mav.command_long_send(1, 1, 22, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
        assert wait(c, "COMMAND_ACK", lambda a: a.command == 22).result == 0
        wait(c, "HEARTBEAT", mode_is(px4.AUTO_TAKEOFF), timeout_s=5)
        wait(c, "HEARTBEAT", mode_is(px4.AUTO_LOITER), timeout_s=20)
        start = wait(c, "LOCAL_POSITION_NED")
        assert start.z == pytest.approx(-2.5, abs=0.6)  # MIS_TAKEOFF_ALT
        for _ in range(10):  # setpoints first, at 10 Hz, then OFFBOARD
            stream(2.0)
            time.sleep(0.05)
        mav.command_long_send(1, 1, 176, 0, 1, px4.MAIN_OFFBOARD, 0, 0, 0, 0, 0)
        ack = wait(c, "COMMAND_ACK", lambda a: a.command == 176, poke=lambda: stream(2.0))
        assert ack.result == 0
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            stream(2.0)
            c.recv_match(blocking=True, timeout=0.05)
        keep = lambda: stream(2.0)  # noqa: E731 (a pause > COM_OF_LOSS_T would end OFFBOARD)
        here = wait(c, "LOCAL_POSITION_NED", poke=keep)
        assert here.x - start.x > 5.0  # 2 m/s north for 5 s of vehicle time, give or take
        hb = wait(c, "HEARTBEAT", lambda m: m.get_srcSystem() == 1, poke=keep)
        assert hb.custom_mode == px4.OFFBOARD
        mav.command_long_send(1, 1, 21, 0, 0, 0, 0, NAN, NAN, NAN, NAN)
        assert wait(c, "COMMAND_ACK", lambda a: a.command == 21).result == 0
        wait(c, "HEARTBEAT", mode_is(px4.AUTO_LAND), timeout_s=5)
        landed = wait(
            c,
            "HEARTBEAT",
            lambda m: m.get_srcSystem() == 1 and not m.base_mode & 128,  # disarmed
            timeout_s=30,
        )
        assert landed.custom_mode == px4.OFFBOARD  # the intention it lands back to (PX4's quirk)
        final = wait(c, "LOCAL_POSITION_NED")
        assert math.isclose(final.z, 0.0, abs_tol=0.2)
    finally:
        c.close()
        stop(host)
