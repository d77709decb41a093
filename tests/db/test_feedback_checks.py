"""Migration 0003: every preferred behaviour in ``feedback`` is CHECKed against its range,
and a database written before it keeps its data (out-of-range answers are set aside)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from db import Database, participation
from db.database import SCHEMA_VERSION_TABLE, _migrations

pytestmark = pytest.mark.fast

RANGES = {
    "pref_inner": (2.0, 25.0),
    "pref_height": (5.0, 80.0),
    "pref_speed": (0.5, 12.0),
    "pref_safety": (1.0, 15.0),
    "pref_formation": (0.0, 1.0),
}
GOOD = {
    "pref_inner": 8.0,
    "pref_height": 20.0,
    "pref_speed": 4.0,
    "pref_safety": 5.0,
    "pref_formation": 0.5,
}


def _v2_database(path: Path) -> Database:
    """A database at schema version 2 (before the checks), with one session."""
    db = Database(path)
    conn = db._conn
    conn.execute(
        f"CREATE TABLE {SCHEMA_VERSION_TABLE} "
        "(version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)"
    )
    for number, name, sql in _migrations():
        if number <= 2:
            conn.executescript(sql)
            conn.execute(
                f"INSERT INTO {SCHEMA_VERSION_TABLE} VALUES (?, ?, 'then')", (number, name)
            )
    conn.executescript(
        "INSERT INTO studies VALUES ('st1', 'study', '{}', 'now');"
        "INSERT INTO participants (id, study_id, created_at) VALUES ('p1', 'st1', 'now');"
        "INSERT INTO sessions (id, study_id, participant_id, condition, seed, token_hash, state,"
        " created_at) VALUES ('s1', 'st1', 'p1', 'plba', 0, 'h', 'running', 'now');"
    )
    return db


def _feedback(db: Database, query_id: str, *, quality: int = 5, **values: float) -> None:
    conn = db._conn
    conn.execute(
        "INSERT INTO queries (id, session_id, decision_idx, state, scene, features, asked_at,"
        " deadline_at, sim_time_s) VALUES (?, 's1', 0, 'answered', 'park', '[]', 'a', 'd', 1.0)",
        (query_id,),
    )
    row = {**GOOD, **values}
    conn.execute(
        "INSERT INTO feedback (query_id, session_id, quality, progress, safety, "
        + ", ".join(row)
        + ", response_time_s, source, created_at) VALUES (?, 's1', ?, 4, 6, "
        + ", ".join("?" for _ in row)
        + ", 2.0, 'viewer', 'now')",
        (query_id, quality, *row.values()),
    )


def test_migration_keeps_the_data_and_sets_out_of_range_answers_aside(tmp_path: Path) -> None:
    db = _v2_database(tmp_path / "plba.sqlite")
    _feedback(db, "q1")
    _feedback(db, "q2", pref_height=1e6)
    before = db.query("SELECT * FROM feedback WHERE query_id = 'q1'")
    assert db.migrate() >= 3
    assert db.query("SELECT * FROM feedback") == before
    aside = db.query("SELECT query_id, pref_height FROM feedback_out_of_range")
    assert aside == [{"query_id": "q2", "pref_height": 1e6}]
    assert db.query("PRAGMA integrity_check") == [{"integrity_check": "ok"}]
    assert db.query("PRAGMA foreign_key_check") == []
    # A withdrawal deletes the answers set aside too.
    participation.withdraw_participant(db, "p1")
    assert db.query("SELECT * FROM feedback_out_of_range") == []
    db.close()


@pytest.mark.parametrize("column", sorted(RANGES))
def test_every_preferred_behaviour_is_checked(tmp_path: Path, column: str) -> None:
    db = Database(tmp_path / "plba.sqlite")
    db.migrate()
    db._conn.executescript(
        "INSERT INTO studies VALUES ('st1', 'study', '{}', 'now');"
        "INSERT INTO participants (id, study_id, created_at) VALUES ('p1', 'st1', 'now');"
        "INSERT INTO sessions (id, study_id, participant_id, condition, seed, token_hash, state,"
        " created_at) VALUES ('s1', 'st1', 'p1', 'plba', 0, 'h', 'running', 'now');"
    )
    low, high = RANGES[column]
    _feedback(db, "q-low", **{column: low})
    _feedback(db, "q-high", **{column: high})
    for i, bad in enumerate((low - 0.01, high + 0.01, 1e6, float("inf"), float("-inf"))):
        with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
            _feedback(db, f"q-bad-{i}", **{column: bad})
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        _feedback(db, "q-rating", quality=8)
    db.close()
