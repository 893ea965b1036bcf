"""``swarm sitl``: simulated quadrotors on UDP that ground stations take for ArduCopter."""

from __future__ import annotations

import argparse
import math


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sitl",
        help="run simulated ArduCopter-like vehicles over MAVLink/UDP",
        description="Vehicle i binds BIND:BASE_PORT+i with sysid SYSID_START+i and answers "
        "whoever talks to it (MAVLink 2, ArduCopter GUIDED semantics).",
    )
    p.add_argument("--count", type=int, default=1, help="number of vehicles (default 1)")
    p.add_argument("--base-port", type=int, default=14560, help="UDP port of vehicle 0")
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
        help="obey only this ground-station sysid (repeatable; default 255)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="start every vehicle with this parameter (repeatable; e.g. FS_GCS_TIMEOUT=30)",
    )
    p.set_defaults(handler=run)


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
    from gcs.mavlink.signing import load_key

    return load_key(path)


def _parse_home(text: str):
    from gcs.geo import Home
    from sitl_quad.errors import SitlError

    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError as e:
        raise SitlError(f"--home must be LAT,LON,ALT, got {text!r}") from e
    return Home(lat, lon, alt)


def run(args: argparse.Namespace) -> int:
    import logging
    import signal
    import sys

    from sitl_quad.errors import SitlError
    from sitl_quad.mavlink.host import SitlHost

    logging.basicConfig(
        level=logging.INFO, stream=sys.stderr, format="%(asctime)s sitl %(message)s"
    )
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
        base_port=args.base_port,
        bind=args.bind,
        home=home or _parse_home("-35.363261,149.165230,584"),
        speedup=args.speedup,
        out=_parse_out(args.out),
        settle_s=args.settle_s,
        signing_key=None if args.signing_key is None else _load_key(args.signing_key),
        gcs_sysids=tuple(args.gcs_sysid or (255,)),
        params=_parse_params(args.param),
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
