"""MAVLink 2 signing and who a vehicle obeys: the verifier alone, then an attacker on loopback."""

import os
import socket
import stat

import pytest
from helpers import wait_until
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_client import free_ports, start_host, stop

from gcs.mavlink import packets
from gcs.mavlink.station import GroundStation
from swarm_mavlink.signing import (
    KeyFileError,
    Verifier,
    generate_key_file,
    load_key,
    now_timestamp,
    sign_outgoing,
)

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _packer(key=None, sysid=255):
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        sign_outgoing(m, key)
    return m


def _arm(packer, target=1):
    return packets.command_long(target, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196).pack(packer)


def test_key_files_are_private_and_never_overwritten(tmp_path):
    path = generate_key_file(tmp_path / "fleet.key")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = load_key(path)
    assert len(key) == 32
    assert path.read_text().strip() == key.hex()
    with pytest.raises(KeyFileError, match="never overwritten"):
        generate_key_file(path)
    os.chmod(path, 0o644)
    with pytest.raises(KeyFileError, match="readable by others"):
        load_key(path)
    bad = tmp_path / "short.key"
    bad.write_text("abcd\n")
    os.chmod(bad, 0o600)
    with pytest.raises(KeyFileError, match="64 hex"):
        load_key(bad)
    with pytest.raises(KeyFileError, match="cannot read"):
        load_key(tmp_path / "missing.key")


def test_the_verifier_accepts_only_valid_fresh_signatures():
    good = _packer(KEY)
    v = Verifier(KEY)
    first = _arm(good)
    assert v.filter(first) == first
    assert v.filter(first) == b""  # the same packet again: a replay
    assert v.counters.replayed == 1
    assert v.filter(_arm(_packer())) == b""  # unsigned
    assert v.filter(_arm(_packer(OTHER))) == b""  # signed with another key
    assert (v.counters.unsigned, v.counters.bad_signature) == (1, 1)
    radio = mav.MAVLink_radio_status_message(200, 190, 10, 10, 10, 0, 0).pack(_packer())
    assert v.filter(radio) == radio  # radios cannot sign: accepted unsigned, as ArduPilot does
    second = _arm(good)
    assert v.filter(first + second) == second  # per frame, inside one datagram
    assert v.filter(b"\x00garbage") == b""
    assert v.counters.malformed == 1


def test_a_forgery_cannot_lock_a_stream_out_and_old_new_streams_are_refused():
    v = Verifier(KEY)
    forger = _packer(OTHER)
    forger.signing.timestamp = now_timestamp() + 10**12  # far in the future
    assert v.filter(_arm(forger)) == b""
    genuine = _arm(_packer(KEY))
    assert v.filter(genuine) == genuine  # pymavlink's own check would reject this now
    stale = _packer(KEY, sysid=42)
    stale.signing.timestamp = now_timestamp() - 2 * 60 * 100_000
    stale.signing.sign_outgoing = True
    assert v.filter(_arm(stale)) == b""  # a new stream over a minute old


@pytest.mark.e2e
def test_an_attacker_on_loopback_moves_nothing_and_replays_are_refused(tmp_path):
    key_file = generate_key_file(tmp_path / "fleet.key")
    key = load_key(key_file)
    port = free_ports(1)
    host = start_host(
        *("--count", "1", "--base-port", str(port), "--settle-s", "1"),
        *("--signing-key", str(key_file)),
    )
    errors = []
    sent = []
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with GroundStation([f"udpout:127.0.0.1:{port}"], signing_key=key) as gs:
            gs.on_message.append(
                lambda link, rec, msg: (
                    errors.append(msg.errors_comm) if msg.get_type() == "SYS_STATUS" else None
                )
            )
            gs.wait_for(lambda: gs.vehicles and gs.vehicles[0].ready, timeout_s=30, what="ready")
            v = gs.vehicles[0]
            link = gs.links[v.link]
            base_errors = errors[-1]
            for packer in (_packer(), _packer(OTHER)):  # unsigned, then forged
                for msg in (
                    packets.command_long(
                        1, mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4
                    ),
                    packets.command_long(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196),
                    packets.velocity_target(1, 0, [3.0, 0.0, -2.0]),
                ):
                    attacker.sendto(msg.pack(packer), ("127.0.0.1", port))
            wait_until(
                lambda: errors[-1] >= base_errors + 6,  # every attack packet counted as refused
                3.0,
                "the six attack packets refused",
                step_s=0.0,
                poke=lambda: gs.pump(0.05),
            )
            assert not v.armed
            assert v.mode != packets.GUIDED
            # The genuine ground station is obeyed; its signed ARM, replayed later, is not.
            link.on_send = lambda _link, buf, msg, _sysid: sent.append((msg.get_type(), buf))
            gs.set_mode(v, packets.GUIDED)
            gs.arm(v)
            arm_packet = [buf for kind, buf in sent if kind == "COMMAND_LONG"][-1]
            gs.wait_for(lambda: v.armed, timeout_s=5, what="armed")
            gs.command(v, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            gs.wait_for(lambda: not v.armed, timeout_s=5, what="disarmed")
            replays_before = errors[-1]
            attacker.sendto(arm_packet, ("127.0.0.1", port))
            wait_until(
                lambda: errors[-1] > replays_before,  # the replay was counted as refused
                3.0,
                "the replay refused",
                step_s=0.0,
                poke=lambda: gs.pump(0.05),
            )
            assert not v.armed
    finally:
        attacker.close()
        stop(host)


@pytest.mark.e2e
def test_unsigned_a_stranger_sysid_is_obeyed_as_arducopter_does():
    """MAVSDK speaks as sysid 245: obeyed, answered, and the ground station keeps its replies.

    With a signing key a stranger without it moves nothing: see the attacker test above.
    """
    port = free_ports(1)
    host = start_host("--count", "1", "--base-port", str(port), "--settle-s", "1")
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.settimeout(0.05)
    try:
        with GroundStation([f"udpout:127.0.0.1:{port}"]) as gs:
            gs.wait_for(lambda: gs.vehicles and gs.vehicles[0].ready, timeout_s=30, what="ready")
            v = gs.vehicles[0]
            other = _packer(sysid=245)  # not SYSID_MYGCS
            hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
            stranger.sendto(hb.pack(other) + _arm(other), ("127.0.0.1", port))
            acks = []
            parser = mav.MAVLink(None)

            def stranger_heard_ack() -> bool:
                gs.pump(0.02)
                try:
                    data = stranger.recv(65536)
                except TimeoutError:
                    return False
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "COMMAND_ACK":
                        acks.append(m)
                return bool(acks)

            wait_until(stranger_heard_ack, 5.0, "the stranger's ARM acknowledged", step_s=0.0)
            assert acks[0].result == mav.MAV_RESULT_ACCEPTED
            gs.wait_for(lambda: v.armed, timeout_s=5, what="armed by the stranger")
            assert not v.lost  # the vehicle still streams to its ground station
    finally:
        stranger.close()
        stop(host)


def _hover(host, alt_m=5.0):
    from sitl_client import command_long

    for cmd, *params in ((176, 1, 4), (400, 1), (22, 0, 0, 0, 0, 0, 0, alt_m)):
        assert host.inject(0, command_long(cmd, *params))[0].result == 0
    for _ in range(15 * 20):
        host.inject(0, _gcs_heartbeat(int(host.vehicles[0].params["SYSID_MYGCS"])))
        host.tick()
        if abs(host.fleet.pos_enu_m[0, 2] - alt_m) < 0.3:
            return
    raise AssertionError("no take-off")


def _gcs_heartbeat(sysid):
    m = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
    m.pack(_packer(sysid=sysid))  # sets the source sysid the vehicle reads
    return m


@pytest.mark.parametrize(
    ("gcs_sysids", "failsafe"), [((255,), True), ((255, 245), False), ((245,), False)]
)
def test_only_sysid_mygcs_feeds_the_gcs_failsafe(gcs_sysids, failsafe):
    """A stranger's HEARTBEATs do not keep the failsafe quiet; --gcs-sysid names who does."""
    from sitl_quad.mavlink.host import SitlHost

    host = SitlHost(  # ticked in process, never opened: no socket
        [[0.0, 0.0, 0.0]], settle_s=0.5, gcs_sysids=gcs_sysids, params={"FS_GCS_TIMEOUT": 2}
    )
    v = host.vehicles[0]
    assert v.params["SYSID_MYGCS"] == gcs_sysids[0]
    host.tick(20)
    _hover(host)  # with SYSID_MYGCS's HEARTBEATs
    for _ in range(4 * 20):  # 4 s of HEARTBEATs from MAVSDK's sysid only
        host.inject(0, _gcs_heartbeat(245))
        host.tick()
    assert v.gcs_failsafe is failsafe
    assert (v.mode == 9) is failsafe  # FS_GCS_ENABLE 5: LAND
