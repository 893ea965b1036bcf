"""The operator's web console at / (issue 16): seam, routes still to come."""

from __future__ import annotations

from fastapi import FastAPI

from api.settings import Settings
from gcs.service import SwarmService


def install_console(app: FastAPI, service: SwarmService, settings: Settings, auth: list) -> None:
    """Add the console's page, its static files and its live stream to ``app``.

    ``auth`` is the dependency list every protected route takes.
    """
