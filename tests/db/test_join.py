"""Joining with consent: the label lookup, the session (with its condition in turn) and
the consent are one write transaction, so a failure leaves nothing behind and joins of
one label at the same moment make one session (it is the kind of transaction
``create_session_in_turn`` takes, whose cross-process behaviour test_condition_turns checks)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from db import Database, NotFound, participation, records
from tests.db.conftest import ConsentFailed, all_at_once, failing_consent

pytestmark = pytest.mark.fast

CONDITIONS = ("plba", "fixed", "linear")


def _database(path: Path) -> Database:
    db = Database(path)
    db.migrate()
    records.create_study(db, "st1", "study", {})
    return db


def _join(
    db: Database, key: str, label: str | None, *, study_id: str = "st1"
) -> tuple[dict[str, Any], bool]:
    return participation.join_with_consent(
        db,
        study_id=study_id,
        label=label,
        session_id=f"s-{key}",
        participant_id=f"p-{key}",
        conditions=CONDITIONS,
        seed=1,
        token_hash=f"hash-{key}",
    )


def _assert_nothing_joined(db: Database) -> None:
    assert db.query("SELECT * FROM sessions") == []
    assert db.query("SELECT * FROM participants") == []
    assert db.query("SELECT kind FROM events") == [{"kind": "study_created"}]


@pytest.mark.parametrize("when", ["before", "after"])
def test_a_failing_consent_write_leaves_no_session(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, when: str
) -> None:
    db = _database(tmp_path / "plba.sqlite")
    monkeypatch.setattr(participation, "record_consent", failing_consent(when))
    with pytest.raises(ConsentFailed):
        _join(db, "1", "P-1")
    _assert_nothing_joined(db)
    monkeypatch.undo()
    # The connection has no transaction left open, and the turn was not taken.
    row, created = _join(db, "2", "P-1")
    assert created and row["id"] == "s-2" and row["condition"] == CONDITIONS[0]
    db.close()


def test_joins_of_one_label_at_once_make_one_session(tmp_path: Path) -> None:
    db = _database(tmp_path / "plba.sqlite")
    count = 16

    def join(i: int) -> tuple[dict[str, Any], bool] | str:
        try:
            return _join(db, str(i), "P-1")
        except participation.LabelTaken as exc:
            return exc.session_id

    results = all_at_once(join, count)
    created = [r for r in results if not isinstance(r, str)]
    assert len(created) == 1 and created[0][1]
    session_id = created[0][0]["id"]
    assert [r for r in results if isinstance(r, str)] == [session_id] * (count - 1)
    sessions = db.query("SELECT id, participant_id, token_hash FROM sessions")
    assert [s["id"] for s in sessions] == [session_id]
    participants = db.query("SELECT id, label, consent_at FROM participants")
    assert len(participants) == 1 and participants[0]["label"] == "P-1"
    assert participants[0]["consent_at"] is not None
    kinds = Counter(r["kind"] for r in db.query("SELECT kind FROM events"))
    assert kinds["session_created"] == 1 and kinds["consent_given"] == 1
    assert kinds["session_link_renewed"] == 0
    # A label hands nothing over: the creator's link is the session's link.
    assert sessions[0]["token_hash"] == created[0][0]["token_hash"]
    db.close()


def test_joins_of_different_labels_at_once_take_turns(tmp_path: Path) -> None:
    db = _database(tmp_path / "plba.sqlite")
    count = 30
    results = all_at_once(lambda i: _join(db, str(i), f"P-{i}"), count)
    assert all(created for _, created in results)
    assert len({row["id"] for row, _ in results}) == count
    rows = db.query("SELECT condition FROM sessions ORDER BY rowid")
    assert [r["condition"] for r in rows] == [CONDITIONS[i % 3] for i in range(count)]
    consented = db.query("SELECT COUNT(*) AS n FROM participants WHERE consent_at IS NOT NULL")
    assert consented == [{"n": count}]
    db.close()


def test_a_pilot_session_is_never_resumed_by_label(tmp_path: Path) -> None:
    db = _database(tmp_path / "plba.sqlite")
    records.create_session_in_turn(
        db,
        session_id="bot",
        participant_id="p-bot",
        study_id="st1",
        participant_label="bot-0",
        conditions=CONDITIONS,
        seed=1,
        token_hash="hash-bot",
        pilot=True,
    )
    row, created = _join(db, "1", "bot-0")
    assert created and row["id"] == "s-1" and row["pilot"] == 0
    assert row["condition"] == CONDITIONS[0], "the pilot took no real participant's turn"
    assert records.get_session(db, "bot")["token_hash"] == "hash-bot"
    with pytest.raises(participation.LabelTaken) as taken:
        _join(db, "2", "bot-0")
    assert taken.value.session_id == "s-1", "the real participant's session, not the pilot's"
    db.close()


def test_an_unknown_study_writes_nothing(tmp_path: Path) -> None:
    db = _database(tmp_path / "plba.sqlite")
    with pytest.raises(NotFound, match="nope"):
        _join(db, "1", "P-1", study_id="nope")
    _assert_nothing_joined(db)
    db.close()
