"""The results store of a campaign: one SQLite file in the output folder, one row per sample x controller.

Rows are written by the client alone, each committed as soon as its run is back,
so an interrupted or crashed campaign keeps every finished run.  The primary key
(sample, controller) makes a second copy of a row impossible (a task run twice,
e.g. after its worker died, is stored once).  The study's fingerprint is stored
too: a folder holding another study's rows is refused rather than mixed.

Statuses: ``ok`` (within the bounds), ``violation`` (finished, outside the
bounds), ``failed`` (the run raised: its reason is stored), ``timeout`` (past the
per-run timeout) and ``lost`` (the task was lost with its worker or cancelled;
such rows are computed again by the next run of the same command).
"""
from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path

from ..core.atomic import strict_json
from ..core.params import ParamError

__all__ = ["ResultStore", "STATUSES", "DONE_STATUSES"]

STATUSES = ("ok", "violation", "failed", "timeout", "lost")
DONE_STATUSES = ("ok", "violation", "failed", "timeout")
"""Rows that a re-run does not compute again (``lost`` ones it does)."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    sample INTEGER NOT NULL,
    sample_name TEXT NOT NULL,
    controller TEXT NOT NULL,
    status TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    rms_error REAL, max_abs_error REAL, saturation_fraction_after_2s REAL, max_abs_u REAL,
    sampled TEXT NOT NULL,
    summary TEXT,
    engine TEXT, wall_time_s REAL,
    PRIMARY KEY (sample, controller)
);
"""

METRIC_COLUMNS = ("rms_error", "max_abs_error", "saturation_fraction_after_2s", "max_abs_u")
"""Per-run metrics stored as columns: the worst joint of the run's summary (rad, rad, share, V)."""


class ResultStore:
    """Rows of one study in ``path`` (created if missing)."""

    def __init__(self, path: str | Path, fingerprint: str, study_name: str):
        self.path = Path(path)
        try:
            self._db = sqlite3.connect(self.path)
            self._db.executescript(_SCHEMA)
            row = self._db.execute("SELECT value FROM meta WHERE key = 'fingerprint'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise ParamError(self.path, "<file>", str(self.path), f"not a campaign results store: {exc}") from None
        if row is None:
            with self._db:
                self._db.executemany("INSERT INTO meta VALUES (?, ?)",
                                     [("fingerprint", fingerprint), ("study", study_name)])
        elif row[0] != fingerprint:
            raise ParamError(self.path, "fingerprint", row[0],
                             f"this folder holds the results of another study (or other settings); the study "
                             f"{study_name!r} has fingerprint {fingerprint}: choose another --out")

    def done(self) -> set[tuple[int, str]]:
        """(sample, controller) of every row a re-run must not compute again."""
        q = f"SELECT sample, controller FROM runs WHERE status IN ({','.join('?' * len(DONE_STATUSES))})"
        return {(int(s), c) for s, c in self._db.execute(q, DONE_STATUSES)}

    def add(self, record: dict) -> bool:
        """Store one run's record (committed at once); False if that row was already stored as done."""
        summary = record.get("summary")
        worst = {k: (max(summary[k]) if summary and k in summary else None) for k in METRIC_COLUMNS}
        worst = {k: (v if v is None or math.isfinite(v) else None) for k, v in worst.items()}
        row = (record["sample"], record["sample_name"], record["controller"], record["status"],
               record.get("reason", ""), *(worst[k] for k in METRIC_COLUMNS),
               json.dumps(strict_json(record.get("sampled", {}))[0], sort_keys=True),
               json.dumps(strict_json(summary)[0]) if summary else None, record.get("engine"),
               record.get("wall_time_s"))
        with self._db:
            cur = self._db.execute("SELECT status FROM runs WHERE sample = ? AND controller = ?",
                                   (record["sample"], record["controller"])).fetchone()
            if cur is not None and cur[0] in DONE_STATUSES:
                return False
            self._db.execute("INSERT OR REPLACE INTO runs VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)", row)
        return True

    def rows(self) -> list[dict]:
        """Every row, ordered by sample then controller; ``sampled`` and ``summary`` decoded."""
        cur = self._db.execute("SELECT * FROM runs ORDER BY sample, controller")
        names = [d[0] for d in cur.description]
        out = []
        for values in cur:
            r = dict(zip(names, values))
            r["sampled"] = json.loads(r["sampled"])
            r["summary"] = json.loads(r["summary"]) if r["summary"] else None
            out.append(r)
        return out

    def close(self) -> None:
        self._db.close()
