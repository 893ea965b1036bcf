"""``swarm router``: a Zenoh router, the meeting point of ground stations and agents on many hosts.

Every ``swarm gcs``, ``swarm agent`` and worker connects to it
(``--zenoh-connect tcp/ROUTER:7447``) instead of to each other, so each host
needs only the router's address and one open TCP port on the router's host.
It is eclipse-zenoh's own router (the Python package opens a session in router
mode), the same routing as the ``zenohd`` of docker-compose.yml, without a
second install. Multicast scouting is off, as everywhere in swarm-gcs: peers
find the router by its endpoint, never by multicast. Several routers (one per
rack, say) meet with ``--connect``.
"""

from __future__ import annotations

import argparse

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"
"""Zenoh's usual router port, on every interface of this host."""


def register(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser(
        "router",
        help="run a Zenoh router that the ground stations and agents of many hosts connect to",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to accept sessions on, repeatable (default {DEFAULT_LISTEN})",
    )
    r.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to route with (tcp/HOST:7447), repeatable",
    )
    r.set_defaults(handler=run)


def router_config(listen: list[str], connect: list[str]) -> dict:
    """The Zenoh configuration of the router: its endpoints, multicast scouting off."""
    doc: dict = {
        "mode": "router",
        "listen": {"endpoints": list(listen) or [DEFAULT_LISTEN]},
        "scouting": {"multicast": {"enabled": False}},
    }
    if connect:
        doc["connect"] = {"endpoints": list(connect)}
    return doc


def run(args: argparse.Namespace) -> int:
    import json
    import logging
    import signal
    import threading

    import zenoh

    from gcs.mesh import MeshError
    from swarm_cli.options import setup_logging

    setup_logging("%(asctime)s router %(message)s")
    log = logging.getLogger("router")
    doc = router_config(args.listen, args.connect)
    try:
        session = zenoh.open(zenoh.Config.from_json5(json.dumps(doc)))
    except zenoh.ZError as e:
        raise MeshError(f"cannot open the Zenoh router on {doc['listen']['endpoints']}: {e}") from e
    stop: list[str] = []
    stopped = threading.Event()

    def on_signal(signum: int, _frame) -> None:
        stop.append("SIGTERM" if signum == signal.SIGTERM else "Ctrl-C")
        stopped.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        endpoints = " ".join(doc["listen"]["endpoints"])
        print(f"swarm router: {session.info.zid()} listening on {endpoints}", flush=True)
        seen: set[str] = set()
        while not stopped.wait(2.0):
            peers = {str(z) for z in session.info.peers_zid()} | {
                str(z) for z in session.info.routers_zid()
            }
            if peers != seen:  # who came and went, for the operator
                came, went = len(peers - seen), len(seen - peers)
                log.info("%d sessions (%d came, %d went)", len(peers), came, went)
                seen = peers
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        session.close()
    log.info("stopped (%s)", stop[0] if stop else "?")
    return 0
