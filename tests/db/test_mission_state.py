"""Saved mission states (one row per session, replaced; gone with the session) and the
trajectories' unique key (migration 0005)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from db import Database, participation, records
from db import live_loop as store
from db import mission_state as saved
from db.database import SCHEMA_VERSION_TABLE, _migrations, utc_now
from tests.db.conftest import add_session, open_query, study_database

pytestmark = pytest.mark.fast


def _sample(sim_time_s: float, drone: int, x_m: float = 1.0) -> dict[str, float | int]:
    return {
        "sim_time_s": sim_time_s,
        "drone": drone,
        "x_m": x_m,
        "y_m": 2.0,
        "z_m": 3.0,
        "vx_mps": 0.0,
        "vy_mps": 0.0,
        "vz_mps": 0.0,
    }


@pytest.fixture
def database() -> Database:
    db = study_database()
    add_session(db, "s1", participant_id="p1", seed=3)
    return db


def test_a_trajectory_sample_is_stored_once(database: Database) -> None:
    store.add_trajectory(database, "s1", [_sample(1.0, 0), _sample(1.0, 1)])
    # a continued mission flies the stretch since its saved state again
    store.add_trajectory(database, "s1", [_sample(1.0, 0, x_m=9.0), _sample(2.0, 0)])
    rows = database.query("SELECT sim_time_s, drone, x_m FROM trajectories ORDER BY id")
    assert [(r["sim_time_s"], r["drone"], r["x_m"]) for r in rows] == [
        (1.0, 0, 1.0),
        (1.0, 1, 1.0),
        (2.0, 0, 1.0),
    ]
    with pytest.raises(sqlite3.IntegrityError, match="UNIQUE"), database.transaction() as tx:
        tx.table("trajectories").insert({"session_id": "s1", **_sample(2.0, 0)})


def test_the_migration_keeps_the_first_of_duplicate_samples(tmp_path: Path) -> None:
    db = Database(tmp_path / "old.sqlite")
    with db.transaction() as tx:
        tx.execute(
            f"CREATE TABLE {SCHEMA_VERSION_TABLE} "
            "(version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)"
        )
    for number, name, sql in _migrations():
        if number < 5:
            db.db.conn.executescript(sql)
            with db.transaction() as tx:
                tx.table(SCHEMA_VERSION_TABLE).insert(
                    {"version": number, "name": name, "applied_at": utc_now()}
                )
    records.create_study(db, "st1", "study", {})
    # the session as a version-4 database stores it (today's records write later columns)
    now = utc_now()
    with db.transaction() as tx:
        tx.table("participants").insert({"id": "p1", "study_id": "st1", "created_at": now})
        tx.table("sessions").insert(
            {
                "id": "s1",
                "study_id": "st1",
                "participant_id": "p1",
                "condition": "plba",
                "seed": 3,
                "token_hash": "hash-s1",
                "state": "created",
                "created_at": now,
            }
        )
    # a mission restarted from t = 0 stored the same samples again, before version 5
    with db.transaction() as tx:
        tx.table("trajectories").insert_all(
            {"session_id": "s1", **s}
            for s in (_sample(1.0, 0), _sample(1.0, 0, x_m=7.0), _sample(2.0, 0))
        )
    db.migrate()
    rows = db.query("SELECT sim_time_s, x_m FROM trajectories ORDER BY sim_time_s")
    assert [(r["sim_time_s"], r["x_m"]) for r in rows] == [(1.0, 1.0), (2.0, 1.0)]
    db.close()


def test_the_saved_state_is_one_row_per_session_replaced(database: Database) -> None:
    assert saved.load(database, "s1") is None
    saved.save(database, "s1", decisions=3, sim_time_s=2.5, progress=0.1, state=b"first")
    saved.save(database, "s1", decisions=4, sim_time_s=3.5, progress=0.2, state=b"second")
    state = saved.load(database, "s1")
    assert state is not None
    assert (state.decisions, state.sim_time_s, state.progress, state.state) == (
        4,
        3.5,
        0.2,
        b"second",
    )
    assert database.query("SELECT COUNT(*) AS n FROM mission_states")[0]["n"] == 1
    with pytest.raises(ValueError, match="decisions"):
        saved.save(database, "s1", decisions=-1, sim_time_s=0.0, progress=0.0, state=b"x")
    with pytest.raises(ValueError, match="sim_time_s"):
        saved.save(database, "s1", decisions=1, sim_time_s=float("nan"), progress=0, state=b"x")
    assert saved.load(database, "s1") == state


def test_the_saved_state_goes_with_its_session(database: Database) -> None:
    add_session(database, "s2", participant_id="p2", seed=3)
    saved.save(database, "s1", decisions=1, sim_time_s=1.0, progress=0.0, state=b"one")
    saved.save(database, "s2", decisions=1, sim_time_s=1.0, progress=0.0, state=b"two")
    participation.withdraw_participant(database, "p1")
    assert saved.load(database, "s1") is None
    assert saved.load(database, "s2") is not None


def test_questions_asked_counts_a_question_asked_again_once(database: Database) -> None:
    assert saved.questions_asked(database, "s1") == (0, None)
    open_query(database, "q1")
    store.expire_query(database, "s1", "q1")
    # the mission stopped while asking; the continued one asked the same decision again
    open_query(database, "q2")
    assert saved.questions_asked(database, "s1") == (1, 1.0)
    assert [q["id"] for q in saved.queries_from(database, "s1", 0)] == ["q1", "q2"]
    assert saved.queries_from(database, "s1", 1) == []
