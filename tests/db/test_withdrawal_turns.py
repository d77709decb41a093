"""Counterbalancing survives a withdrawal: a withdrawn participant's assignment stays
counted in the condition turn as a tombstone (study, condition, pilot flag, times), and
the tombstone holds nothing about the participant."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import pytest

from db import Database, export, participation, records

pytestmark = pytest.mark.fast

CONDITIONS = ("A", "B")


@pytest.fixture
def db(tmp_path: Path) -> Database:
    database = Database(tmp_path / "plba.sqlite")
    database.migrate()
    records.create_study(database, "st1", "study", {})
    return database


def _join(db: Database, n: int) -> str:
    row, created = participation.join_with_consent(
        db,
        study_id="st1",
        label=f"PROLIFIC-{n}",
        session_id=f"s{n}",
        participant_id=f"p{n}",
        conditions=CONDITIONS,
        seed=n,
        token_hash=f"hash-{n}",
    )
    assert created
    return str(row["condition"])


def test_arrival_after_a_withdrawal_continues_the_turn(db: Database) -> None:
    assert [_join(db, 1), _join(db, 2)] == ["A", "B"]
    participation.withdraw_participant(db, "p1")
    assert _join(db, 3) == "A"
    assert _join(db, 4) == "B"


def test_the_turn_of_create_session_in_turn_counts_tombstones_of_its_kind(db: Database) -> None:
    def create(n: int, *, pilot: bool) -> str:
        return records.create_session_in_turn(
            db,
            session_id=f"s{n}",
            participant_id=f"p{n}",
            study_id="st1",
            participant_label=None,
            conditions=CONDITIONS,
            seed=n,
            token_hash=f"hash-{n}",
            pilot=pilot,
        )

    assert [create(1, pilot=False), create(2, pilot=True)] == ["A", "A"]
    participation.withdraw_participant(db, "p1")
    assert create(3, pilot=False) == "B"  # the withdrawn real session still counts
    assert create(4, pilot=True) == "B"  # pilot turns are their own
    assert records.count_assignments(db, "st1", pilot=False) == 2


def test_tombstones_keep_no_personal_data_in_the_database_or_the_export(db: Database) -> None:
    _join(db, 1)
    participation.withdraw_participant(db, "p1")
    (stone,) = db.query("SELECT * FROM assignment_tombstones")
    assert set(stone) == {"id", "study_id", "condition", "pilot", "assigned_at", "withdrawn_at"}
    assert (stone["study_id"], stone["condition"], stone["pilot"]) == ("st1", "A", 0)
    for fmt in ("csv", "jsonl"):
        archive = zipfile.ZipFile(io.BytesIO(export.export_study(db, "st1", fmt)))
        text = archive.read(f"assignment_tombstones.{fmt}").decode()
        assert "A" in text
        for secret in ("PROLIFIC-1", "p1", "s1", "hash-1"):
            assert secret not in text
        tables = json.loads(archive.read("codebook.json"))["tables"]
        assert set(tables["assignment_tombstones"]) == set(stone)
        everything = "".join(archive.read(n).decode() for n in archive.namelist())
        assert "PROLIFIC-1" not in everything
