"""Command-line options shared by several commands, and the Namespace -> object glue.

Only swarm_cli knows about argparse: these helpers turn flags into the plain
objects (a LinkModel, parameters, a key, a Wind) that the packages below take.
"""

from __future__ import annotations

import argparse
import contextlib


def setup_logging(fmt: str = "%(asctime)s %(name)s %(message)s") -> None:
    """INFO to stderr with a time stamp, for the long-running commands."""
    import logging
    import sys

    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format=fmt)


def service_options(p: argparse.ArgumentParser) -> None:
    """``--api`` and what the REST service needs (shared with ``swarm up``)."""
    a = p.add_argument_group("REST service (instead of one --scenario mission)")
    a.add_argument("--api", metavar="HOST:PORT", help="serve the REST API (e.g. 127.0.0.1:8000)")
    a.add_argument("--token-file", metavar="FILE", help="bearer token (else $SWARM_API_TOKEN)")
    a.add_argument("--data-dir", default="runs", metavar="DIR", help="mission logs (default runs)")
    a.add_argument("--db", metavar="FILE", help="mission history (default DIR/missions.sqlite3)")
    a.add_argument(
        "--home", metavar="LAT,LON,ALT", help="origin of the mission frame (default: first home)"
    )
    a.add_argument(
        "--geofence-radius",
        type=float,
        default=500.0,
        metavar="M",
        help="a circle this far about home (default 500; FENCE_RADIUS)",
    )
    a.add_argument(
        "--geofence-alt",
        type=float,
        default=120.0,
        metavar="M",
        help="the ceiling above home (default 120; FENCE_ALT_MAX)",
    )
    a.add_argument(
        "--fence",
        metavar="FILE",
        help="the fence as ArduPilot keeps it (JSON, as GET /fence gives it), or the geoFence "
        "of a QGroundControl .plan (its zones within --geofence-radius/--geofence-alt)",
    )


def foxglove_option(p: argparse.ArgumentParser) -> None:
    """``--foxglove HOST:PORT``: the live topics on a Foxglove WebSocket server."""
    f = p.add_argument_group("Foxglove live")
    f.add_argument(
        "--foxglove",
        metavar="HOST:PORT",
        help="serve the log's topics live to the Foxglove app (e.g. 127.0.0.1:8765; default "
        "off). Foxglove's WebSocket protocol has no authentication: anyone who reaches the "
        "port watches the swarm (read-only), so keep it on loopback or a trusted network",
    )


def foxglove_address_of(args: argparse.Namespace) -> tuple[str, int] | None:
    """``--foxglove`` as (host, port), None when off; a bad value is a SettingsError."""
    if not getattr(args, "foxglove", None):
        return None
    from api.settings import parse_address

    return parse_address(args.foxglove, flag="--foxglove")


def signing_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing with the fleet key (swarm keys generate FILE)",
    )


def mesh_options(p: argparse.ArgumentParser) -> None:
    """The section V sensing options (beyond the scenario's range), shared with ``swarm agent``."""
    m = p.add_argument_group("mesh model (the paper's section V future work)")
    m.add_argument("--latency", type=float, default=0.0, metavar="S", help="added delay, s")
    m.add_argument("--jitter", type=float, default=0.0, metavar="S", help="extra random delay")
    m.add_argument("--loss", type=float, default=0.0, metavar="P", help="state loss probability")
    m.add_argument(
        "--k-nearest", type=int, default=None, metavar="K", help="hear only the K nearest"
    )
    m.add_argument("--seed", type=int, default=0, help="seed of the loss and jitter draws")


def link_model_of(args: argparse.Namespace):
    from gcs.sensing import LinkModel

    return LinkModel(latency_s=args.latency, jitter_s=args.jitter, loss=args.loss, seed=args.seed)


def params_of(args: argparse.Namespace, params):
    """The scenario's parameters with ``--k-nearest`` applied."""
    import dataclasses

    if args.k_nearest is None:
        return params
    sensing = dataclasses.replace(params.sensing, k_nearest=args.k_nearest)
    return dataclasses.replace(params, sensing=sensing)


def signing_key_of(args: argparse.Namespace) -> bytes | None:
    """The fleet key from ``--signing-key FILE`` (None: signing off)."""
    from swarm_mavlink.signing import load_key

    return None if getattr(args, "signing_key", None) is None else load_key(args.signing_key)


def add_wind_args(p: argparse.ArgumentParser) -> None:
    """``--wind-mps``, ``--wind-from-deg``, ``--gust-mps``, ``--gust-tau-s``, ``--seed``.

    Shared with ``swarm scenario run``; :func:`wind_from_args` turns them into a Wind.
    """
    g = p.add_argument_group("wind (off by default: still air, the paper's model)")
    g.add_argument("--wind-mps", type=float, default=0.0, help="steady wind speed, m/s")
    g.add_argument(
        "--wind-from-deg",
        type=float,
        default=0.0,
        help="direction the wind blows FROM, deg clockwise from north (0 = north wind)",
    )
    g.add_argument("--gust-mps", type=float, default=0.0, help="gust std per horizontal axis")
    g.add_argument("--gust-tau-s", type=float, default=3.0, help="gust correlation time, s")
    g.add_argument(
        "--wind-drag-per-s",
        type=float,
        default=None,
        help="linear drag on the airspeed, 1/s (default 0.3: 0.98 N at 5 m/s for 0.65 kg)",
    )
    g.add_argument("--seed", type=int, default=0, help="seed of the gusts and the GPS noise")


def wind_from_args(args: argparse.Namespace):
    """The Wind the flags describe, or None when they describe still air (the default)."""
    from sitl_quad.params import Wind

    drag = {} if args.wind_drag_per_s is None else {"drag_per_s": args.wind_drag_per_s}
    with flags_named(_WIND_FLAGS):
        wind = Wind(
            speed_mps=args.wind_mps,
            from_deg=args.wind_from_deg,
            gust_mps=args.gust_mps,
            gust_tau_s=args.gust_tau_s,
            seed=args.seed,
            **drag,
        )
    still = wind.speed_mps == 0.0 and wind.gust_mps == 0.0 and args.wind_drag_per_s is None
    return None if still else wind


_WIND_FLAGS = {
    "Wind.speed_mps": "--wind-mps",
    "Wind.from_deg": "--wind-from-deg",
    "Wind.gust_mps": "--gust-mps",
    "Wind.gust_tau_s": "--gust-tau-s",
    "Wind.drag_per_s": "--wind-drag-per-s",
    "Wind.seed": "--seed",
}


@contextlib.contextmanager
def flags_named(flags: dict[str, str]):
    """A bad value's error names the flag the user typed, then the field."""
    from sitl_quad.errors import AirframeError, SitlError

    try:
        yield
    except AirframeError as e:
        flag = next((f for name, f in flags.items() if str(e).startswith(name + " ")), None)
        if flag is None:
            raise
        raise SitlError(f"{flag}: {e}") from None
