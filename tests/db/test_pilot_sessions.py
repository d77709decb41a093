"""Pilot sessions in the database: the migration that adds the flag, and every reader
that must tell pilot sessions from real ones (training rows, condition counts,
resumption by label, the preference table, the export)."""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import zipfile
from pathlib import Path

import pytest

from db import Database, dashboard, participation, records
from db import database as database_module
from db import live_loop as store
from db.export import export_study
from tests.db.conftest import add_session, answer, answered, study_database

pytestmark = pytest.mark.fast


@pytest.fixture
def database() -> Database:
    db = study_database()
    add_session(db, "real", label="P-1")
    add_session(db, "bot", pilot=True, label="bot-0")
    answered(db, "q-real", "real", height=30.0)
    answered(db, "q-bot", "bot", height=70.0)
    return db


def test_version_1_database_upgrades_in_place(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A database made before pilot sessions existed keeps its rows and gains the flag
    (every old session is a real one). Its answers were given at swarm-state features,
    not place descriptors, so they stay in the data but train no model."""
    path = tmp_path / "old.sqlite"
    bundled = database_module._migrations()
    with monkeypatch.context() as patch:
        patch.setattr(database_module, "_migrations", lambda: [m for m in bundled if m[0] == 1])
        old = Database(path)
        assert old.migrate() == 1
        records.create_study(old, "st1", "study", {})
        with old.transaction() as tx:
            tx.execute(
                "INSERT INTO participants (id, study_id, label, withdrawn, created_at) "
                "VALUES ('p1', 'st1', 'P-1', 0, '2026-01-01T00:00:00+00:00')"
            )
            tx.execute(
                "INSERT INTO sessions (id, study_id, participant_id, condition, seed, "
                "token_hash, state, created_at) VALUES ('s1', 'st1', 'p1', 'plba', 3, 'h1', "
                "'finished', '2026-01-01T00:00:00+00:00')"
            )
        with old.transaction() as tx:
            tx.table("queries").insert(
                {
                    "id": "q1",
                    "session_id": "s1",
                    "decision_idx": 0,
                    "state": "pending",
                    "scene": "park",
                    "features": "[0.1, 0.2]",
                    **{
                        f"{p}_{n}": v
                        for p in ("cur", "pred")
                        for n, v in zip(
                            ("inner", "height", "speed", "safety", "formation"),
                            (8.0, 20.0, 4.0, 5.0, 0.5),
                            strict=True,
                        )
                    },
                    **{
                        f"var_{n}": 1.0 for n in ("inner", "height", "speed", "safety", "formation")
                    },
                    "asked_at": "2026-01-01T00:00:00+00:00",
                    "deadline_at": "2099-01-01T00:00:00+00:00",
                    "sim_time_s": 1.0,
                }
            )
        answer(old, "q1", session_id="s1")
        assert "pilot" not in {c["name"] for c in old.query("PRAGMA table_info(sessions)")}
        old.close()

    upgraded = Database(path)
    assert upgraded.migrate() == max(m[0] for m in bundled) >= 2
    applied = upgraded.query("SELECT version, name FROM schema_migrations ORDER BY version")
    assert [r["version"] for r in applied] == [m[0] for m in bundled]
    assert records.get_session(upgraded, "s1")["pilot"] == 0
    assert store.study_training_rows(upgraded, "st1") == []
    assert [r["query_id"] for r in upgraded.query("SELECT query_id FROM feedback")] == ["q1"]
    assert records.count_sessions(upgraded, "st1", pilot=False) == 1
    # The flag is a strict boolean and a new real session defaults to it.
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"), upgraded.transaction() as tx:
        tx.execute("UPDATE sessions SET pilot = 2 WHERE id = 's1'")
    assert records.get_session(upgraded, "s1")["pilot"] == 0
    upgraded.close()
    again = Database(path)
    assert again.migrate() == max(m[0] for m in bundled)
    again.close()


def test_pilot_answers_are_no_training_rows(database: Database) -> None:
    rows = store.study_training_rows(database, "st1")
    assert [r["query_id"] for r in rows] == ["q-real"]
    assert [r["query_id"] for r in store.study_training_rows(database, "st1", "plba")] == ["q-real"]
    # Stored all the same: the pilot's feedback is kept for the export.
    assert store.get_feedback(database, "q-bot")["pref_height"] == 70.0


def test_sessions_are_counted_apart_and_recorded(database: Database) -> None:
    assert records.count_sessions(database, "st1", pilot=False) == 1
    assert records.count_sessions(database, "st1", pilot=True) == 1
    created = database.query(
        "SELECT session_id, payload FROM events WHERE kind = 'session_created' ORDER BY id"
    )
    assert [(e["session_id"], json.loads(e["payload"])["pilot"]) for e in created] == [
        ("real", False),
        ("bot", True),
    ]


def test_a_visitor_never_resumes_a_pilot_session(database: Database) -> None:
    assert participation.find_session_by_label(database, "st1", "bot-0") is None
    found = participation.find_session_by_label(database, "st1", "P-1")
    assert found is not None and found["id"] == "real"


def test_dashboard_lists_the_flag_and_leaves_pilots_out_of_the_preferences(
    database: Database,
) -> None:
    rows = {r.id: r.pilot for r in dashboard.session_rows(database, "st1")}
    assert rows == {"real": False, "bot": True}
    (park,) = dashboard.preference_table(database, "st1")
    assert park["n"] == 1 and park["mean"]["height"] == 30.0


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_export_marks_pilot_sessions_and_their_feedback(database: Database, fmt: str) -> None:
    archive = zipfile.ZipFile(io.BytesIO(export_study(database, "st1", fmt)))  # type: ignore[arg-type]
    codebook = json.loads(archive.read("codebook.json"))["tables"]

    def rows(table: str) -> list[dict[str, object]]:
        text = archive.read(f"{table}.{fmt}").decode()
        if fmt == "csv":
            return list(csv.DictReader(io.StringIO(text)))
        return [json.loads(line) for line in text.splitlines()]

    for table, key in (("sessions", "id"), ("feedback", "session_id")):
        assert codebook[table]["pilot"]["range"] == "0|1"
        assert "pilot" in codebook[table]["pilot"]["meaning"]
        flags = {str(r[key]): str(r["pilot"]) for r in rows(table)}
        assert flags == {"real": "0", "bot": "1"}, table
