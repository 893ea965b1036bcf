"""API settings: where to listen, the bearer token, where runs and history live.

Built by :func:`load_settings` from arguments and the environment (never at
import time). The token comes from ``SWARM_API_TOKEN`` or a token file; a
non-loopback address without a token is refused, since anyone who can reach
the port could otherwise fly the swarm.
"""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from gcs.errors import GcsError

TOKEN_ENV = "SWARM_API_TOKEN"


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
    return Settings(
        host=host,
        port=port,
        token=token,
        data_dir=Path(data_dir),
        db_path=None if db_path is None else Path(db_path),
    )
