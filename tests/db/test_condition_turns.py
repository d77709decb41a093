"""Counterbalanced condition assignment: the turn is counted and taken in one write
transaction, so sessions created at the same moment, by threads of one process or by
processes sharing the file, never share a turn."""

from __future__ import annotations

import multiprocessing
import multiprocessing.synchronize
import sqlite3
from collections import Counter
from pathlib import Path

import pytest

from db import Database, NotFound, records
from tests.db.conftest import all_at_once

pytestmark = pytest.mark.fast

CONDITIONS = ("plba", "fixed", "linear")
TIMEOUT_S = 120.0
"""Generous: the barrier and the joins only guard against a hang on a loaded machine."""


def _database(path: Path) -> Database:
    db = Database(path)
    db.migrate()
    records.create_study(db, "st1", "study", {})
    return db


def _create(db: Database, session_id: str, *, pilot: bool) -> str:
    return records.create_session_in_turn(
        db,
        session_id=session_id,
        participant_id=f"p-{session_id}",
        study_id="st1",
        participant_label=None,
        conditions=CONDITIONS,
        seed=1,
        token_hash=f"hash-{session_id}",
        pilot=pilot,
    )


def _assert_in_turn(db: Database, *, pilot: bool, expected: int) -> None:
    """The study's sessions of one kind took the conditions in turn, in order of insertion."""
    rows = db.query(
        "SELECT condition FROM sessions WHERE study_id = 'st1' AND pilot = ? ORDER BY rowid",
        (int(pilot),),
    )
    assert len(rows) == expected
    assigned = [r["condition"] for r in rows]
    assert assigned == [CONDITIONS[i % len(CONDITIONS)] for i in range(expected)]
    counts = Counter(assigned)
    assert max(counts.values()) - min(counts.get(c, 0) for c in CONDITIONS) <= 1


@pytest.mark.parametrize("sessions", [30, 31])
def test_threads_creating_sessions_at_once_take_turns(tmp_path: Path, sessions: int) -> None:
    db = _database(tmp_path / "plba.sqlite")
    assigned = all_at_once(lambda i: _create(db, f"s{i}", pilot=False), sessions)
    counts = Counter(assigned)
    assert max(counts.values()) - min(counts.values()) <= 1
    if sessions % len(CONDITIONS) == 0:
        assert set(counts.values()) == {sessions // len(CONDITIONS)}
    _assert_in_turn(db, pilot=False, expected=sessions)
    db.close()


def test_pilot_and_real_sessions_at_once_keep_turns_of_their_own(tmp_path: Path) -> None:
    db = _database(tmp_path / "plba.sqlite")
    kinds = [i % 2 == 1 for i in range(61)]  # 31 real and 30 pilot sessions, interleaved
    all_at_once(lambda i: _create(db, f"s{i}", pilot=kinds[i]), len(kinds))
    _assert_in_turn(db, pilot=False, expected=31)
    _assert_in_turn(db, pilot=True, expected=30)
    assert records.count_sessions(db, "st1", pilot=True) == 30
    db.close()


def _process_work(
    path: str, worker: int, count: int, barrier: multiprocessing.synchronize.Barrier
) -> None:
    """A process of its own on the same file: wait for the others, then create sessions."""
    db = Database(path)
    try:
        barrier.wait()
        for j in range(count):
            _create(db, f"s{worker}-{j}", pilot=j % 2 == 1)
    finally:
        db.close()


@pytest.mark.slow
def test_processes_sharing_the_file_take_turns(tmp_path: Path) -> None:
    path = tmp_path / "plba.sqlite"
    _database(path).close()
    workers, per_worker = 4, 12
    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(workers, timeout=TIMEOUT_S)
    processes = [
        context.Process(target=_process_work, args=(str(path), w, per_worker, barrier))
        for w in range(workers)
    ]
    for process in processes:
        process.start()
    for process in processes:
        process.join(TIMEOUT_S)
    for process in processes:
        if process.is_alive():
            process.kill()
    assert [p.exitcode for p in processes] == [0] * workers
    db = Database(path)
    _assert_in_turn(db, pilot=False, expected=workers * per_worker // 2)
    _assert_in_turn(db, pilot=True, expected=workers * per_worker // 2)
    db.close()


def test_unknown_study_writes_nothing(tmp_path: Path) -> None:
    db = _database(tmp_path / "plba.sqlite")
    with pytest.raises(NotFound, match="nope"):
        records.create_session_in_turn(
            db,
            session_id="s1",
            participant_id="p1",
            study_id="nope",
            participant_label="P-1",
            conditions=CONDITIONS,
            seed=1,
            token_hash="hash1",
        )
    assert db.query("SELECT * FROM participants") == []
    assert db.query("SELECT * FROM sessions") == []
    assert db.query("SELECT kind FROM events") == [{"kind": "study_created"}]
    # The connection is left usable, with no transaction open.
    assert _create(db, "s2", pilot=False) == "plba"
    db.close()


def test_an_error_after_the_count_rolls_the_turn_back(tmp_path: Path) -> None:
    db = _database(tmp_path / "plba.sqlite")
    assert _create(db, "s1", pilot=False) == "plba"
    with pytest.raises(sqlite3.IntegrityError, match="UNIQUE"):
        _create(db, "s1", pilot=False)  # the same session id again
    assert _create(db, "s2", pilot=False) == "fixed"
    assert len(db.query("SELECT * FROM participants")) == 2
    db.close()
