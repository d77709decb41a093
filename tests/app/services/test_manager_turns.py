"""The session manager's counterbalanced assignment under participants arriving at once
(the API serves each request in a thread of its pool): conditions stay balanced, and
pilot sessions keep a turn of their own."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.core.config import Settings
from app.services.manager import SessionManager
from db import Database, NotFound, records
from tests.db.conftest import all_at_once

pytestmark = pytest.mark.fast

CONDITIONS = ["plba", "fixed", "linear"]


@pytest.fixture
def database(tmp_path: Path) -> Iterator[Database]:
    db = Database(tmp_path / "plba.sqlite")
    db.migrate()
    records.create_study(db, "st1", "study", {"conditions": CONDITIONS})
    yield db
    db.close()


@pytest.fixture
def manager(tmp_path: Path, database: Database) -> SessionManager:
    settings = Settings(db_path=tmp_path / "plba.sqlite", admin_token="t" * 32, seed_demo=False)
    return SessionManager(database, settings, with_viewer=False)


def _create_at_once(manager: SessionManager, kinds: list[bool]) -> dict[str, bool]:
    """One session per entry of ``kinds`` (pilot or not), all requested at the same
    moment; returns each created session's pilot flag by id."""

    def create(i: int) -> str:
        session_id, _ = manager.create_session("st1", f"P-{i}", None, pilot=kinds[i])
        return session_id

    created = dict(zip(all_at_once(create, len(kinds)), kinds, strict=True))
    assert len(created) == len(kinds)
    return created


def _counts(database: Database, *, pilot: bool) -> Counter[str]:
    rows = database.query(
        "SELECT condition FROM sessions WHERE study_id = 'st1' AND pilot = ?", (int(pilot),)
    )
    return Counter(r["condition"] for r in rows)


def _assert_balanced(counts: Counter[str], sessions: int) -> None:
    assert sum(counts.values()) == sessions
    per_condition = [counts.get(c, 0) for c in CONDITIONS]
    assert max(per_condition) - min(per_condition) <= 1, counts
    if sessions % len(CONDITIONS) == 0:
        assert per_condition == [sessions // len(CONDITIONS)] * len(CONDITIONS), counts


@pytest.mark.parametrize("sessions", [36, 37])
def test_participants_arriving_at_once_are_balanced(
    manager: SessionManager, database: Database, sessions: int
) -> None:
    _create_at_once(manager, [False] * sessions)
    _assert_balanced(_counts(database, pilot=False), sessions)
    assert _counts(database, pilot=True) == Counter()


def test_pilots_arriving_with_participants_keep_their_own_turn(
    manager: SessionManager, database: Database
) -> None:
    kinds = [i % 2 == 1 for i in range(61)]  # 31 real and 30 pilot sessions, interleaved
    created = _create_at_once(manager, kinds)
    _assert_balanced(_counts(database, pilot=False), 31)
    _assert_balanced(_counts(database, pilot=True), 30)
    for session_id, pilot in created.items():
        assert records.get_session(database, session_id)["pilot"] == int(pilot)
    # The next of each kind continues its own turn.
    real, _ = manager.create_session("st1", "late", None)
    assert records.get_session(database, real)["condition"] == CONDITIONS[31 % 3]
    pilot_id, _ = manager.create_session("st1", "bot-late", None, pilot=True)
    assert records.get_session(database, pilot_id)["condition"] == CONDITIONS[30 % 3]


def test_unknown_study_is_not_found_and_writes_nothing(
    manager: SessionManager, database: Database
) -> None:
    with pytest.raises(NotFound):
        manager.create_session("nope", "P-1", None)
    assert database.query("SELECT * FROM sessions") == []
    assert database.query("SELECT * FROM participants") == []
