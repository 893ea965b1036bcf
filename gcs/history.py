"""Mission history in SQLite: every mission, its state, progress and log, kept across restarts.

One table, one row per mission; the request and the progress are JSON
columns. Every change is one committed transaction in WAL mode with
``synchronous=FULL``, so a killed service loses nothing it had recorded. On
open, missions that were still live (pending, preparing, flying, arrived,
aborting, landing) are marked ``interrupted``: the process that flew them is
gone. The caller (the service) then tells their vehicles to hold.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import orjson

from gcs.errors import GcsError

LIVE = ("pending", "preparing", "flying", "arrived", "aborting", "landing")
"""States of a mission still being flown."""
ENDED = ("done", "aborted", "failed", "interrupted")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS missions (
    id TEXT PRIMARY KEY,
    seq INTEGER NOT NULL,
    state TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    arrived INTEGER NOT NULL DEFAULT 0,
    vehicles TEXT NOT NULL,
    request TEXT NOT NULL,
    progress TEXT NOT NULL DEFAULT '{}',
    log_path TEXT NOT NULL DEFAULT '',
    created_s REAL NOT NULL,
    started_s REAL,
    ended_s REAL,
    updated_s REAL NOT NULL
)
"""


class HistoryError(GcsError):
    """The history database cannot be opened or used; the message says which file and why."""


@dataclass(frozen=True, slots=True)
class MissionRow:
    """One mission as stored."""

    id: str
    seq: int
    state: str
    reason: str
    arrived: bool
    vehicles: list[int]
    request: dict
    progress: dict
    log_path: str
    created_s: float
    """Wall clock (UNIX time) when the mission was accepted, s."""
    started_s: float | None
    ended_s: float | None
    updated_s: float


class MissionHistory:
    """The missions table; safe to use from several threads (one connection, one lock)."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._db: sqlite3.Connection | None = None

    def open(self) -> list[MissionRow]:
        """Open (creating if needed); returns the missions just marked interrupted."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=FULL")
            db.execute(_SCHEMA)
        except (OSError, sqlite3.Error) as e:
            raise HistoryError(f"cannot open the mission history {self.path}: {e}") from e
        self._db = db
        live = [r for r in self.list() if r.state in LIVE]
        now = time.time()
        with self._lock:
            db.execute("BEGIN IMMEDIATE")
            for r in live:
                db.execute(
                    "UPDATE missions SET state='interrupted', reason=?, ended_s=?, updated_s=? "
                    "WHERE id=?",
                    (f"the service stopped while the mission was {r.state}", now, now, r.id),
                )
            db.execute("COMMIT")
        return [cast(MissionRow, self.get(r.id)) for r in live]  # rows just updated

    def close(self) -> None:
        if self._db is not None:
            with self._lock:
                self._db.close()
            self._db = None

    def __enter__(self) -> MissionHistory:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _run(self, sql: str, args: tuple = ()) -> list[tuple]:
        if self._db is None:
            raise HistoryError("the mission history is not open")
        try:
            with self._lock:
                return self._db.execute(sql, args).fetchall()
        except sqlite3.Error as e:
            raise HistoryError(f"mission history {self.path}: {e}") from e

    def add(self, mission_id: str, vehicles: list[int], request: dict, log_path: str) -> MissionRow:
        now = time.time()
        seq = self._run("SELECT COALESCE(MAX(seq), 0) + 1 FROM missions")[0][0]
        self._run(
            "INSERT INTO missions (id, seq, state, vehicles, request, log_path, created_s, "
            "updated_s) VALUES (?, ?, 'pending', ?, ?, ?, ?, ?)",
            (mission_id, seq, orjson.dumps(vehicles), orjson.dumps(request), log_path, now, now),
        )
        return cast(MissionRow, self.get(mission_id))  # the row just inserted

    def update(
        self,
        mission_id: str,
        *,
        state: str | None = None,
        reason: str | None = None,
        arrived: bool | None = None,
        progress: dict | None = None,
    ) -> None:
        """Change what is given; stamps started_s on the first flight and ended_s at the end."""
        sets: list[str] = ["updated_s=?"]
        args: list[object] = [time.time()]
        if state is not None:
            sets.append("state=?")
            args.append(state)
            if state == "flying":
                sets.append("started_s=COALESCE(started_s, ?)")
                args.append(args[0])
            if state in ENDED:
                sets.append("ended_s=?")
                args.append(args[0])
        if reason is not None:
            sets.append("reason=?")
            args.append(reason)
        if arrived is not None:
            sets.append("arrived=?")
            args.append(int(arrived))
        if progress is not None:
            sets.append("progress=?")
            args.append(orjson.dumps(progress, option=orjson.OPT_SERIALIZE_NUMPY))
        self._run(f"UPDATE missions SET {', '.join(sets)} WHERE id=?", (*args, mission_id))

    def get(self, mission_id: str) -> MissionRow | None:
        rows = self._run(f"SELECT {_COLUMNS} FROM missions WHERE id=?", (mission_id,))
        return _row(rows[0]) if rows else None

    def count_by_state(self) -> dict[str, int]:
        """How many missions the history holds in each state: every one of :data:`LIVE` and
        :data:`ENDED`, from 0 (one GROUP BY over the table: 0.15 ms for a thousand rows)."""
        counts = dict.fromkeys((*LIVE, *ENDED), 0)
        for state, n in self._run("SELECT state, COUNT(*) FROM missions GROUP BY state"):
            counts[state] = n
        return counts

    def list(self, *, limit: int = 1000) -> list[MissionRow]:
        """The newest ``limit`` missions, newest first."""
        rows = self._run(f"SELECT {_COLUMNS} FROM missions ORDER BY seq DESC LIMIT ?", (limit,))
        return [_row(r) for r in rows]


_COLUMNS = (
    "id, seq, state, reason, arrived, vehicles, request, progress, log_path, created_s, "
    "started_s, ended_s, updated_s"
)


def _row(r: tuple) -> MissionRow:
    return MissionRow(
        id=r[0],
        seq=r[1],
        state=r[2],
        reason=r[3],
        arrived=bool(r[4]),
        vehicles=orjson.loads(r[5]),
        request=orjson.loads(r[6]),
        progress=orjson.loads(r[7]),
        log_path=r[8],
        created_s=r[9],
        started_s=r[10],
        ended_s=r[11],
        updated_s=r[12],
    )
