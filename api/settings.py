"""API settings: where to listen, the bearer token, where runs and history live.

Built by :func:`load_settings` from arguments and the environment (never at
import time). The token comes from ``SWARM_API_TOKEN`` or a token file; a
non-loopback address without a token is refused, since anyone who can reach
the port could otherwise fly the swarm. The limits on what a client may cost
(:mod:`api.limits`) come from ``SWARM_API_MAX_BODY_BYTES``,
``SWARM_API_MAX_STREAMS`` and ``SWARM_API_MAX_STREAMS_PER_CLIENT``.
"""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from gcs.errors import GcsError

TOKEN_ENV = "SWARM_API_TOKEN"
MAX_BODY_ENV = "SWARM_API_MAX_BODY_BYTES"
MAX_STREAMS_ENV = "SWARM_API_MAX_STREAMS"
MAX_STREAMS_PER_CLIENT_ENV = "SWARM_API_MAX_STREAMS_PER_CLIENT"
MIB = 2**20


class SettingsError(GcsError, ValueError):
    """A setting is wrong; the message names it."""


@dataclass(frozen=True, slots=True)
class Settings:
    host: str = "127.0.0.1"
    port: int = 8000
    token: str | None = None
    """Bearer token every route but /healthz requires; None: no authentication (loopback only)."""
    data_dir: Path = Path("runs")
    """Mission logs go to ``data_dir/<mission id>/run.mcap``."""
    db_path: Path | None = None
    """The SQLite history (default ``data_dir/missions.sqlite3``)."""
    max_sse_hz: float = 20.0
    """The fastest /telemetry rate a client may ask for, Hz."""
    max_body_bytes: int = 4 * MIB
    """The largest request body the API reads, bytes (413 past it, before it is read).

    The largest legitimate body is a mission with a QGroundControl plan of 1000 items
    (swarm_core.path.MAX_WAYPOINTS), a fence of 10 polygons of 100 vertices and 20
    circles, and 1000 obstacles (MissionIn's cap): 0.44 MiB as compact JSON, 1.1 MiB
    indented as QGroundControl writes its files. 4 MiB leaves room for that and more,
    while a body at the limit takes the parser tens of milliseconds, not seconds."""
    max_streams: int = 64
    """Long-lived streams (/telemetry, /console/live) open at once, all clients (503 past it)."""
    max_streams_per_client: int = 8
    """Long-lived streams one client address may hold open (429 past it): a few consoles and
    scripts; a console reconnecting holds one."""

    @property
    def history_path(self) -> Path:
        return self.db_path or self.data_dir / "missions.sqlite3"


def parse_address(text: str, flag: str = "--api") -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8000`` for IPv6) to (host, port); SettingsError names ``flag``
    (the API's ``--api``, the Foxglove server's ``--foxglove``)."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host:
        raise SettingsError(f"{flag} must be HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise SettingsError(f"{flag} port must be a number, got {port!r}") from None
    if not 0 <= number <= 65535:
        raise SettingsError(f"{flag} port must be 0-65535, got {number}")
    return host, number


def is_loopback(host: str) -> bool:
    """Whether ``host`` is reachable from this machine only (then no token is needed)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def load_settings(
    address: str,
    *,
    data_dir: str | Path = "runs",
    db_path: str | Path | None = None,
    token_file: str | Path | None = None,
    environ: Mapping[str, str] | None = None,
) -> Settings:
    environ = os.environ if environ is None else environ
    host, port = parse_address(address)
    token = environ.get(TOKEN_ENV) or None
    if token_file is not None:
        try:
            token = Path(token_file).read_text().strip() or None
        except OSError as e:
            raise SettingsError(f"cannot read the token file {token_file}: {e.strerror}") from e
        if token is None:
            raise SettingsError(f"the token file {token_file} is empty")
    if token is not None and len(token) < 16:
        raise SettingsError("the API token must be at least 16 characters")
    if token is None and not is_loopback(host):
        raise SettingsError(
            f"refusing to serve the API on {host} without a token: set {TOKEN_ENV} or "
            "--token-file, or bind to 127.0.0.1"
        )
    defaults = Settings()
    return Settings(
        host=host,
        port=port,
        token=token,
        data_dir=Path(data_dir),
        db_path=None if db_path is None else Path(db_path),
        max_body_bytes=_count(environ, MAX_BODY_ENV, defaults.max_body_bytes),
        max_streams=_count(environ, MAX_STREAMS_ENV, defaults.max_streams),
        max_streams_per_client=_count(
            environ, MAX_STREAMS_PER_CLIENT_ENV, defaults.max_streams_per_client
        ),
    )


def _count(environ: Mapping[str, str], name: str, default: int) -> int:
    """A positive integer from ``environ[name]``; SettingsError names the variable."""
    text = environ.get(name)
    if text is None or not text.strip():
        return default
    try:
        value = int(text)
    except ValueError:
        raise SettingsError(f"{name} must be a whole number, got {text!r}") from None
    if value < 1:
        raise SettingsError(f"{name} must be at least 1, got {value}")
    return value
