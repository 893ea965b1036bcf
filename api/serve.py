"""Serving the REST API from a ground-station process (``swarm gcs --api``, ``swarm up``)."""

from __future__ import annotations

import argparse
import contextlib
import signal

import uvicorn


class _Server(uvicorn.Server):
    """uvicorn's server, but a SIGTERM or Ctrl-C only ends the serving.

    uvicorn re-raises the signal it caught once it has shut down, which kills the
    process before the caller's ``finally`` runs: the service would not finish
    its logs and ``swarm up`` would leave its SITL child running.
    """

    @contextlib.contextmanager
    def capture_signals(self):
        handled = (signal.SIGINT, signal.SIGTERM)
        previous = {sig: signal.signal(sig, self.handle_exit) for sig in handled}
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def serve(args: argparse.Namespace, urls: list[str], *, home=None, on_ready=None) -> int:
    """Run the REST service until SIGTERM or Ctrl-C (uvicorn's graceful shutdown)."""
    import logging
    import sys

    from api.app import create_app
    from api.settings import load_settings
    from gcs.cli import signing_key_of
    from gcs.geo import Home
    from gcs.geofence import Geofence
    from gcs.history import MissionHistory
    from gcs.service import SwarmService

    settings = load_settings(
        args.api, data_dir=args.data_dir, db_path=args.db, token_file=args.token_file
    )
    if args.home:
        home = Home.parse(args.home)
    logging.basicConfig(
        level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(message)s"
    )
    service = SwarmService(
        urls,
        history=MissionHistory(settings.history_path),
        runs_dir=settings.data_dir,
        swarm_id=args.swarm_id,
        zenoh_listen=args.zenoh_listen,
        zenoh_connect=args.zenoh_connect,
        home=home,
        geofence=Geofence(radius_m=args.geofence_radius, max_alt_m=args.geofence_alt),
        rate_hz=args.rate,
        signing_key=signing_key_of(args),
    )
    service.start()
    try:
        app = create_app(service, settings, manage_service=False)
        config = uvicorn.Config(
            app, host=settings.host, port=settings.port, log_level="warning", lifespan="on"
        )
        server = _Server(config)
        print(
            f"swarm gcs: API on http://{settings.host}:{settings.port} (OpenAPI at /docs)",
            file=sys.stderr,
            flush=True,
        )
        if on_ready is not None:
            on_ready(server)
        server.run()
    finally:
        service.stop()
    return 0
