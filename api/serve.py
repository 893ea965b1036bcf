"""Serving the REST API from a ground-station process (``swarm gcs --api``, ``swarm up``)."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

import uvicorn

GRACEFUL_SHUTDOWN_S = 2
"""On SIGTERM, requests still open after this long (event streams) are cancelled."""
WEB_NICE = 10
"""The web thread's niceness (Linux): the flight loop (nice 0) wins the CPU when both want it."""


def lower_web_priority(nice: int = WEB_NICE) -> bool:
    """Give this thread (the one about to run uvicorn) and the threads it starts later
    ``nice``, on Linux, where a thread's id names it alone to ``setpriority``.

    On a loaded machine the web server's work (parsing, streaming frames to viewers)
    and the flight loop want the same CPUs; at equal priority the loop waits its turn
    and its commands go out late. The loop, its watchdog and the HEARTBEAT thread are
    started before this and keep nice 0. Measured in docs/flood.md. Elsewhere (where it
    would renice the whole process) nothing is changed; returns whether it was done.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, max(os.getpriority(os.PRIO_PROCESS, tid), nice))
    except OSError:  # a sandbox that forbids it: the API serves at the loop's priority
        return False
    return True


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


def serve(service, settings, *, on_ready=None) -> int:
    """Serve the REST API over ``service`` until SIGTERM or Ctrl-C (uvicorn's graceful shutdown).

    The caller built the service (swarm_cli is the composition root); this
    starts it, serves, and stops it on the way out whatever happened.
    """
    from api.app import create_app

    service.start()
    try:
        lower_web_priority()  # after the loop's threads started: they keep their priority
        app = create_app(service, settings, manage_service=False)
        # An open stream (/telemetry, /console/live) never ends by itself: without a limit
        # uvicorn's graceful shutdown would wait for it forever, and SIGTERM never finish.
        config = uvicorn.Config(
            app,
            host=settings.host,
            port=settings.port,
            log_level="warning",
            lifespan="on",
            timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
        )
        server = _Server(config)
        app.state.should_exit = lambda: server.should_exit  # streams end themselves on SIGTERM
        print(
            f"swarm gcs: API on http://{settings.host}:{settings.port}"
            " (console at /, OpenAPI at /docs)",
            file=sys.stderr,
            flush=True,
        )
        if on_ready is not None:
            on_ready(server)
        server.run()
    finally:
        service.stop()
    return 0
