"""Parsing what one vehicle sends in one second: pymavlink against swarm_mavlink.fastwire.

The datagrams are what our SITL really sends a ground station: a
``SimVehicle`` in flight is given the SET_MESSAGE_INTERVAL requests the ground
station makes on first contact (gcs.mavlink.station.STREAMS_HZ, positions at
10 Hz), then asked for its streams tick by tick through two simulated seconds
(the second one kept: the first starts every stream at once);
each message is packed by pymavlink into its own datagram, as the SITL's
endpoint sends them. Both parsers parse that second's datagrams through one
parser each (as a Link keeps one per address), unsigned and signed (the signed
frames carry the 13 signature bytes a Verifier lets through). Reported in
microseconds per message; the two results are checked equal before timing.
Also timed: each type of that mix alone, and the vehicle's side (what the
SITL host parses: 10 Hz velocity setpoints and the 1 Hz HEARTBEAT).
Results go to benchmarks/results/bench_fastwire.json.
"""

from __future__ import annotations

import argparse
import sys

import _one_core  # first, before numpy: one core, one thread  # noqa: F401
from _common import REPO, write_json
from _machine import machine, print_machine
from _timing import stats_ms, time_calls

TICK_S = 0.02
"""The SITL host's telemetry tick (50 Hz)."""


def vehicle_second(signed: bool) -> list[bytes]:
    """One vehicle-second of our SITL's stream datagrams to a ground station."""
    import numpy as np
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from gcs.mavlink import packets
    from gcs.mavlink.station import STREAMS_HZ
    from sitl_quad.battery import BatteryReading
    from sitl_quad.mavlink.vehicle import SimVehicle, VehicleView
    from sitl_quad.params import StabilizerGains
    from swarm_mavlink.geo import Home
    from swarm_mavlink.signing import sign_outgoing

    v = SimVehicle(7, [0.0, 0.0, 0.0], Home(), gains=StabilizerGains(), settle_s=0.0)
    view = VehicleView(
        pos_enu_m=np.array([12.3, -45.6, 20.1]),
        vel_enu_mps=np.array([1.7, -0.4, 0.2]),
        euler_rad=np.array([0.03, -0.05, 1.2]),
        rates_flu_rps=np.array([0.01, -0.02, 0.1]),
        thrust_n=14.9,
        battery=BatteryReading(11.4, 9.8, 812.0, 9.4, 0.03),
    )
    for msg_id, hz in STREAMS_HZ.items():
        v.handle(packets.set_message_interval(7, msg_id, hz), 0.0, view)
    packer = mav.MAVLink(None, srcSystem=7, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
    if signed:
        sign_outgoing(packer, bytes(range(32)))
    out = []
    ticks = round(1.0 / TICK_S)
    for k in range(2 * ticks):  # the first second sends every stream at once: not kept
        for m in v.streams(k * TICK_S, view):
            data = m.pack(packer)
            packer.seq = (packer.seq + 1) % 256
            if k >= ticks:
                out.append(data)
    return out


def station_second() -> list[bytes]:
    """One vehicle-second of what the ground station sends it: 10 Hz velocity setpoints, 1 Hz
    HEARTBEAT (the SITL host's side of the wire)."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from gcs.mavlink import packets

    packer = mav.MAVLink(None, srcSystem=255, srcComponent=mav.MAV_COMP_ID_MISSIONPLANNER)
    msgs = [packets.heartbeat()]
    msgs += [packets.velocity_target(7, 1000 + 100 * k, (1.2, -0.7, 0.1)) for k in range(10)]
    out = []
    for m in msgs:
        out.append(m.pack(packer))
        packer.seq = (packer.seq + 1) % 256
    return out


def msgname(datagram: bytes) -> str:
    """The type of a datagram's (first, MAVLink 2) frame."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    return mav.mavlink_map[int.from_bytes(datagram[7:10], "little")].msgname


def per_message_us(parse, parser, data: list[bytes], seconds: float) -> dict:
    """Timing stats of parsing ``data`` one datagram at a time, per message (us in the keys)."""

    def run() -> None:
        for d in data:
            parse(parser, d)

    times = time_calls(run, warmup=20, min_time_s=seconds, min_reps=50, max_reps=100_000)
    stats = stats_ms(times, per=len(data))
    return {**stats, "median_us_per_message": stats["median_ms"] * 1e3}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="timed per measure, at least")
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_fastwire.json"))
    args = ap.parse_args()

    from collections import Counter

    from swarm_mavlink.fastwire import LAYOUTS, parse_datagram_fast
    from swarm_mavlink.wire import new_parser, parse_datagram

    print("MAVLink datagram parsing: pymavlink vs fastwire (in process, one core)")
    print_machine()
    result: dict = {"machine": machine(), "tick_s": TICK_S, "results": {}}
    mixes = {
        "unsigned": lambda: vehicle_second(False),
        "signed": lambda: vehicle_second(True),
        "to_vehicle": station_second,
    }
    for label, make in mixes.items():
        data = make()
        kinds = Counter(msgname(d) for d in data)
        handled = sum(
            n for k, n in kinds.items() if any(c.cls.msgname == k for c in LAYOUTS.values())
        )
        ref = [parse_datagram(new_parser(), d) for d in data]
        fast = [parse_datagram_fast(new_parser(), d) for d in data]
        assert [(str(m), b) for ms, b in ref for m in ms] == [
            (str(m), b) for ms, b in fast for m in ms
        ], "the two parsers disagree"
        print(f"\n{label}: {len(data)} datagrams per vehicle-second, {handled} of hot types")
        print("  " + ", ".join(f"{k} {n}" for k, n in kinds.most_common()))
        row: dict = {"datagrams_per_vehicle_s": len(data), "hot": handled, "mix": dict(kinds)}
        for name, parse in (("pymavlink", parse_datagram), ("fastwire", parse_datagram_fast)):
            stats = row[name] = per_message_us(parse, new_parser(), data, args.seconds)
            print(
                f"  {name:<10} {stats['median_ms'] * 1e3:6.2f} us/message (median)"
                f"  min {stats['min_ms'] * 1e3:.2f}  p90 {stats['p90_ms'] * 1e3:.2f}"
            )
        speedup = row["pymavlink"]["median_ms"] / row["fastwire"]["median_ms"]
        row["speedup"] = speedup
        saved_ms = (row["pymavlink"]["median_ms"] - row["fastwire"]["median_ms"]) * len(data)
        row["saved_us_per_vehicle_s"] = saved_ms * 1e3
        row["saved_core_pct_at_1000_vehicles"] = saved_ms * 1000 / 1000 * 100
        print(
            f"  speed-up {speedup:.2f}x; {saved_ms * 1e3:.0f} us of CPU saved per vehicle-second"
            f" ({saved_ms * 100:.1f}% of a core at 1000 vehicles)"
        )
        if label == "unsigned":  # where the time goes, type by type
            row["by_type_us"] = {}
            for kind in kinds:
                one = [next(d for d in data if msgname(d) == kind)]
                a, b = (
                    per_message_us(p, new_parser(), one, args.seconds / 10)["median_us_per_message"]
                    for p in (parse_datagram, parse_datagram_fast)
                )
                row["by_type_us"][kind] = {"pymavlink": a, "fastwire": b}
                print(f"    {kind:<26} {a:6.2f} -> {b:5.2f} us")
        result["results"][label] = row
    out = write_json(args.json, result)
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
