"""GET /metrics in the Prometheus text format (issue 16): seam, the route still to come."""

from __future__ import annotations

from fastapi import FastAPI

from gcs.service import SwarmService


def install_metrics(app: FastAPI, service: SwarmService, auth: list) -> None:
    """Add /metrics to ``app``; ``auth`` is the dependency list every protected route takes."""
