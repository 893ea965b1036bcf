"""The one exception root of the scenarios package.

Everything that can go wrong between a scenario file and a runnable
:class:`~scenarios.schema.Scenario` (unreadable file, bad TOML, unknown key,
wrong type, a value swarm_core rejects) surfaces as :class:`ScenarioError`, so
a CLI or an API route has a single thing to catch and a message that points at
the file and the place in it. It is a ``ValueError``, like swarm_core's
``ParameterError``, so plain ``except ValueError`` keeps working.
"""

from __future__ import annotations

from pathlib import Path


class ScenarioError(ValueError):
    """A scenario file or a scenario run is invalid; the message says where and why.

    The message reads ``<path>: <where>: <reason>`` with the parts that are
    known; the parts are also kept as attributes for callers that format their
    own report.
    """

    def __init__(self, reason: str, *, path: Path | None = None, where: str | None = None) -> None:
        self.reason = reason
        """What was wrong, e.g. ``unknown key 'k_xmax'``."""
        self.path = path
        """The scenario file, when the error came from one."""
        self.where = where
        """The place in the file: ``top level``, ``[gains]``, ``obstacles[1]``, ..."""
        parts = [str(p) for p in (path, where) if p is not None]
        super().__init__(": ".join([*parts, reason]))
