"""Wiring the REST service from flags (``swarm gcs --api``, ``swarm up``)."""

from __future__ import annotations

import argparse

from swarm_cli.options import foxglove_address_of, setup_logging, signing_key_of


def serve_api(args: argparse.Namespace, urls: list[str], *, home=None, on_ready=None) -> int:
    """Build the settings and the swarm service the flags describe, then serve the API
    (and Foxglove live over the service's live bus with ``--foxglove``)."""
    from api.serve import serve
    from api.settings import load_settings
    from flightlog.live import LiveBus
    from gcs.history import MissionHistory
    from gcs.service import SwarmService
    from swarm_mavlink.geo import Home

    foxglove_at = foxglove_address_of(args)
    settings = load_settings(
        args.api, data_dir=args.data_dir, db_path=args.db, token_file=args.token_file
    )
    if args.home:
        home = Home.parse(args.home)
    setup_logging()
    bus = LiveBus()
    # Foxglove first: a port in use fails before the service opens its links.
    live = None if foxglove_at is None else start_foxglove(bus, *foxglove_at)
    try:
        service = SwarmService(
            urls,
            history=MissionHistory(settings.history_path),
            runs_dir=settings.data_dir,
            swarm_id=args.swarm_id,
            zenoh_listen=args.zenoh_listen,
            zenoh_connect=args.zenoh_connect,
            home=home,
            geofence=fence_of(args),
            rate_hz=args.rate,
            signing_key=signing_key_of(args),
            live=bus,
        )
        return serve(service, settings, on_ready=on_ready)
    finally:
        if live is not None:
            live.stop()


def fence_of(args: argparse.Namespace):
    """The fence the flags give: ``--fence FILE`` (a fence record, or a .plan's geoFence within
    the --geofence-* limits), else the circle and ceiling of --geofence-radius/--geofence-alt.
    FenceError (or PlanError) naming the file and what is wrong."""
    import json
    from pathlib import Path

    from gcs.fence import Fence, FenceError
    from gcs.qgc_plan import read_plan

    limits = Fence.cylinder(args.geofence_radius, args.geofence_alt)
    if not getattr(args, "fence", None):
        return limits
    path = Path(args.fence)
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise FenceError(f"--fence {path}: cannot read it: {e.strerror or e}") from e
    except ValueError as e:
        raise FenceError(f"--fence {path}: not JSON: {e}") from e
    try:
        if isinstance(record, dict) and record.get("fileType") == "Plan":
            return read_plan(record, base_fence=limits).fence
        return Fence.from_record(record)
    except ValueError as e:  # FenceError, PlanError
        raise FenceError(f"--fence {path}: {e}") from e


def start_foxglove(bus, host: str, port: int):
    """A Foxglove live server over ``bus``, announced on stderr like the API."""
    import sys

    from api.settings import is_loopback
    from flightlog.foxglove_live import FoxgloveLive

    live = FoxgloveLive.start(bus, host, port)
    print(
        f"swarm gcs: Foxglove live on {live.url} (open it in Foxglove: Open connection)",
        file=sys.stderr,
        flush=True,
    )
    if not is_loopback(host):
        print(
            f"swarm gcs: warning: Foxglove live has no authentication: anyone who reaches "
            f"{host} port {live.port} sees the swarm",
            file=sys.stderr,
            flush=True,
        )
    return live
