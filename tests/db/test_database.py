"""The database: migrations, atomic writes, query state changes, export."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import pytest

from db import Database, NotFound, records
from db import live_loop as store
from db.database import _migrations
from db.export import export_study
from tests.db.conftest import add_session, study_database
from tests.db.conftest import answer as _answer
from tests.db.conftest import open_query as _open

pytestmark = pytest.mark.fast


@pytest.fixture
def database() -> Database:
    db = study_database({"query_budget": 3})
    add_session(db, "s1", participant_id="p1", label="P-1", seed=3)
    return db


def test_migrate_is_idempotent_and_versioned(tmp_path: Path) -> None:
    db = Database(tmp_path / "x.sqlite")
    latest = max(number for number, _, _ in _migrations())
    assert latest >= 2
    assert db.migrate() == latest
    assert db.migrate() == latest
    assert len(db.query("SELECT * FROM schema_migrations")) == latest
    assert db.query("PRAGMA journal_mode")[0]["journal_mode"] == "wal"
    assert {"studies", "sessions", "feedback", "events"} <= set(db.table_names())


def test_answer_then_second_answer_conflicts(database: Database) -> None:
    _open(database)
    _answer(database, "q1", session_id="s1")
    assert store.get_query(database, "q1")["state"] == "answered"
    with pytest.raises(store.QueryConflict, match="answered"):
        _answer(database, "q1", session_id="s1")
    assert len(database.query("SELECT * FROM feedback")) == 1


def test_expired_query_cannot_be_answered(database: Database) -> None:
    _open(database)
    assert store.expire_query(database, "s1", "q1")
    assert not store.expire_query(database, "s1", "q1")
    with pytest.raises(store.QueryConflict, match="expired"):
        _answer(database, "q1", session_id="s1")


def test_other_sessions_query_conflicts(database: Database) -> None:
    add_session(database, "s2", participant_id="p2", seed=3)
    _open(database, "q2", "s2")
    with pytest.raises(store.QueryConflict, match="not a query of this session"):
        _answer(database, "q2", session_id="s1")


def test_failed_write_leaves_nothing_half_written(database: Database) -> None:
    """A rating outside 1-7 violates the CHECK after the query update: both roll back."""
    _open(database)
    with pytest.raises(Exception, match="CHECK"):
        _answer(database, "q1", session_id="s1", quality=9)
    assert store.get_query(database, "q1")["state"] == "pending"
    assert database.query("SELECT * FROM feedback") == []


def test_session_state_changes_are_events(database: Database) -> None:
    records.set_session_state(database, "s1", "running")
    records.set_session_state(database, "s1", "finished", completion_code="ABC")
    kinds = [e["kind"] for e in database.query("SELECT kind FROM events ORDER BY id")]
    assert kinds[-2:] == ["session_running", "session_finished"]
    assert records.get_session(database, "s1")["completion_code"] == "ABC"
    with pytest.raises(NotFound):
        records.set_session_state(database, "nope", "running")


def test_model_versions_count_up(database: Database) -> None:
    v1 = store.add_model_version(
        database, study_id="st1", kind="fit", num_data=2, metrics={}, params=b"one"
    )
    v2 = store.add_model_version(
        database,
        study_id="st1",
        kind="update",
        num_data=3,
        metrics={"error_before": 0.1},
        params=b"two",
    )
    assert (v1, v2) == (1, 2)
    assert store.latest_model_params(database, "st1") == (3, b"two")


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_export_has_every_table_and_a_complete_codebook(database: Database, fmt: str) -> None:
    _open(database)
    _answer(database, "q1", session_id="s1")
    archive = zipfile.ZipFile(io.BytesIO(export_study(database, "st1", fmt)))  # type: ignore[arg-type]
    names = set(archive.namelist())
    assert "codebook.json" in names and f"feedback.{fmt}" in names
    codebook = json.loads(archive.read("codebook.json"))["tables"]
    feedback = archive.read(f"feedback.{fmt}").decode()
    if fmt == "csv":
        header = feedback.splitlines()[0].split(",")
        assert len(feedback.splitlines()) == 2
    else:
        header = list(json.loads(feedback.splitlines()[0]))
    assert set(header) == set(codebook["feedback"])
    assert "token_hash" not in archive.read(f"sessions.{fmt}").decode()


def test_export_rejects_unknown_format_and_study(database: Database) -> None:
    with pytest.raises(ValueError, match="fmt"):
        export_study(database, "st1", "xml")  # type: ignore[arg-type]
    with pytest.raises(NotFound):
        export_study(database, "nope", "csv")
