"""``swarm sitl``: simulated quadrotors on UDP that ground stations take for ArduCopter."""

from __future__ import annotations

import argparse
import math

from swarm_cli.options import add_wind_args, flags_named, setup_logging, wind_from_args

BASE_PORTS = {"ardupilot": 14560, "px4": 18570}
"""--base-port by autopilot: ours, and PX4 SITL's GCS-link port of instance 0."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sitl",
        help="run simulated ArduCopter-like (or PX4-like) vehicles over MAVLink/UDP",
        description="Vehicle i binds BIND:BASE_PORT+i with sysid SYSID_START+i and answers "
        "whoever talks to it (MAVLink 2; ArduCopter GUIDED semantics, or PX4's with "
        "--autopilot px4).",
    )
    p.add_argument("--count", type=int, default=1, help="number of vehicles (default 1)")
    p.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="answer as ArduCopter (default) or as PX4 (modes, OFFBOARD, parameters, "
        "AUTOPILOT_VERSION); --param takes that autopilot's names",
    )
    p.add_argument(
        "--base-port",
        type=int,
        default=None,
        help="UDP port of vehicle 0 (default 14560; with --autopilot px4, 18570 as PX4 SITL's "
        "GCS link of instance 0)",
    )
    p.add_argument("--sysid-start", type=int, default=1, help="sysid of vehicle 0")
    p.add_argument(
        "--home",
        default=None,
        help="LAT,LON,ALT of the frame origin (default: the scenario's home, else ArduPilot's "
        "SITL field); write --home=-35.3,149.1,584 for a negative latitude",
    )
    p.add_argument("--spacing-m", type=float, default=10.0, help="grid spacing (default 10)")
    p.add_argument("--scenario", help="spawn at a scenario's start positions (on the ground)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated time per wall time")
    p.add_argument("--out", help="also stream every vehicle to udp:HOST:PORT (e.g. QGC's 14550)")
    p.add_argument("--bind", default="127.0.0.1", help="address to bind (default loopback)")
    p.add_argument("--settle-s", type=float, default=3.0, help="seconds until ready to arm")
    p.add_argument("--duration", type=float, help="stop after this many wall seconds")
    p.add_argument(
        "--signing-key", metavar="FILE", help="sign packets, refuse unsigned ones (swarm keys)"
    )
    p.add_argument(
        "--gcs-sysid",
        action="append",
        type=int,
        metavar="SYSID",
        help="the ground station's sysid, SYSID_MYGCS (repeatable; default 255): only its "
        "HEARTBEAT keeps the GCS failsafe quiet. As on ArduCopter, commands are obeyed from "
        "any sysid; with --signing-key only signed packets are accepted (PX4 mode: any "
        "MAV_TYPE_GCS HEARTBEAT counts, as on PX4)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="start every vehicle with this parameter, by its autopilot's name (repeatable; e.g. "
        "FS_GCS_TIMEOUT=30, or COM_OF_LOSS_T=2 with --autopilot px4)",
    )
    add_wind_args(p)
    add_battery_args(p)
    g = p.add_argument_group("GPS noise (all 0 by default: exact positions)")
    g.add_argument(
        "--gps-sigma-h-m", type=float, default=0.0, help="white noise per horizontal axis, m"
    )
    g.add_argument("--gps-sigma-v-m", type=float, default=0.0, help="white noise vertically, m")
    g.add_argument(
        "--gps-walk-m",
        type=float,
        default=0.0,
        help="std of the slowly wandering bias per horizontal axis, m",
    )
    g.add_argument(
        "--gps-walk-v-m",
        type=float,
        default=None,
        help="std of the wandering bias vertically, m (default: --gps-walk-m)",
    )
    g.add_argument(
        "--gps-walk-tau-s", type=float, default=60.0, help="correlation time of the bias, s"
    )
    p.set_defaults(handler=run)


def add_battery_args(p: argparse.ArgumentParser) -> None:
    """The simulated packs: capacity, charge at start, cells (BATT_* parameters via --param)."""
    g = p.add_argument_group("batteries (default: a full 3S 3300 mAh LiPo per vehicle)")
    g.add_argument(
        "--battery-mah",
        metavar="MAH[,MAH...]",
        help="pack capacity, mAh: one for all or one per vehicle (BATT_CAPACITY starts at it)",
    )
    g.add_argument(
        "--battery-start-pct",
        metavar="PCT[,PCT...]",
        help="charge at start, %% of capacity: one for all or one per vehicle (default 100)",
    )
    g.add_argument(
        "--battery-cells",
        type=int,
        default=3,
        help="cells in series (default 3; BATT_LOW_VOLT starts at 3.5 V per cell)",
    )


def _number_list(text: str | None, flag: str) -> list[float] | None:
    from sitl_quad.errors import SitlError

    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise SitlError(f"{flag} must be numbers separated by commas, got {text!r}") from None


def battery_from_args(args: argparse.Namespace) -> dict:
    """The SitlHost keyword arguments of the battery flags."""
    from sitl_quad.battery import BatteryPack

    return {
        "battery": BatteryPack(cells=args.battery_cells),
        "battery_mah": _number_list(args.battery_mah, "--battery-mah"),
        "battery_start_pct": _number_list(args.battery_start_pct, "--battery-start-pct"),
    }


_GPS_FLAGS = {
    "GpsNoiseParams.sigma_h_m": "--gps-sigma-h-m",
    "GpsNoiseParams.sigma_v_m": "--gps-sigma-v-m",
    "GpsNoiseParams.walk_h_m": "--gps-walk-m",
    "GpsNoiseParams.walk_v_m": "--gps-walk-v-m",
    "GpsNoiseParams.walk_tau_s": "--gps-walk-tau-s",
}


def _gps_from_args(args: argparse.Namespace):
    from sitl_quad.gps import GpsNoiseParams

    with flags_named(_GPS_FLAGS):
        return GpsNoiseParams(
            sigma_h_m=args.gps_sigma_h_m,
            sigma_v_m=args.gps_sigma_v_m,
            walk_h_m=args.gps_walk_m,
            walk_v_m=args.gps_walk_m if args.gps_walk_v_m is None else args.gps_walk_v_m,
            walk_tau_s=args.gps_walk_tau_s,
        )


def _parse_params(items: list[str]) -> dict[str, float]:
    from sitl_quad.errors import SitlError

    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name:
                raise ValueError
            params[name.strip().upper()] = float(value)
        except ValueError:
            raise SitlError(f"--param must look like NAME=VALUE, got {item!r}") from None
    return params


def grid(count: int, spacing_m: float):
    """Spawn points on the ground: a square grid, east then north."""
    import numpy as np

    cols = max(1, math.ceil(math.sqrt(count)))
    k = np.arange(count)
    return np.stack([(k % cols) * spacing_m, (k // cols) * spacing_m, np.zeros(count)], axis=1)


def _parse_out(text: str | None):
    if text is None:
        return None
    scheme, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme != "udp" or not host or not port.isdigit():
        from sitl_quad.errors import SitlError

        raise SitlError(f"--out must look like udp:HOST:PORT, got {text!r}")
    return host, int(port)


def _load_key(path: str) -> bytes:
    from swarm_mavlink.signing import load_key

    return load_key(path)


def _parse_home(text: str):
    from sitl_quad.errors import SitlError
    from swarm_mavlink.geo import Home

    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError as e:
        raise SitlError(f"--home must be LAT,LON,ALT, got {text!r}") from e
    return Home(lat, lon, alt)


def run(args: argparse.Namespace) -> int:
    import logging
    import signal

    from sitl_quad.errors import SitlError
    from sitl_quad.mavlink.host import SitlHost

    setup_logging("%(asctime)s sitl %(message)s")
    if args.count < 1:
        raise SitlError(f"--count must be >= 1, got {args.count}")
    home = None if args.home is None else _parse_home(args.home)
    if args.scenario:
        from scenarios import load_scenario

        scenario = load_scenario(args.scenario)
        home = home or scenario.home
        spawn = scenario.state.pos_enu_m.copy()
        spawn[:, 2] = 0.0
        if args.count not in (1, len(spawn)):
            raise SitlError(
                f"--scenario {args.scenario} has {len(spawn)} vehicles, not {args.count}"
            )
    else:
        spawn = grid(args.count, args.spacing_m)
    host = SitlHost(
        spawn,
        sysid_start=args.sysid_start,
        base_port=args.base_port or BASE_PORTS[args.autopilot],
        bind=args.bind,
        home=home or _parse_home("-35.363261,149.165230,584"),
        speedup=args.speedup,
        out=_parse_out(args.out),
        settle_s=args.settle_s,
        signing_key=None if args.signing_key is None else _load_key(args.signing_key),
        gcs_sysids=tuple(args.gcs_sysid or (255,)),
        params=_parse_params(args.param),
        wind=wind_from_args(args),
        gps=_gps_from_args(args),
        seed=args.seed,
        **battery_from_args(args),
        autopilot=args.autopilot,
    )
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append("SIGTERM"))
    with host:
        try:
            host.run(lambda: bool(stop), max_wall_s=args.duration or math.inf)
        except KeyboardInterrupt:
            stop.append("Ctrl-C")
    logging.getLogger("sitl").info(
        "stopped (%s) at %.1f s simulated, real-time factor %.3f",
        stop[0] if stop else "duration",
        host.sim_time_s,
        host.real_time_factor,
    )
    return 0
