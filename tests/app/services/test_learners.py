"""The learner registry: one learner per study condition, built by the factory it is
given, and a clear error for a condition that names no learner."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from app.schemas import StudyConfig
from app.services.learner import StudyLearner
from app.services.learners import Learners, UnknownCondition
from db import Database, NotFound, records

pytestmark = pytest.mark.fast


@pytest.fixture
def database(tmp_path: Path) -> Iterator[Database]:
    db = Database(tmp_path / "plba.sqlite")
    db.migrate()
    records.create_study(db, "st1", "study", {"conditions": ["plba", "fixed"]})
    yield db
    db.close()


def test_an_unknown_condition_is_an_error_naming_it(database: Database) -> None:
    with pytest.raises(UnknownCondition, match="'plbaa'") as raised:
        Learners(database).get("st1", "plbaa")
    assert "plba, linear, fixed, last_answer" in str(raised.value)
    with pytest.raises(NotFound):
        Learners(database).get("st_missing", "plba")


def test_each_condition_has_one_learner_from_the_factory(database: Database) -> None:
    built: list[tuple[str, str, bool]] = []

    def make(db: Database, study_id: str, condition: str, config: StudyConfig) -> StudyLearner:
        built.append((study_id, condition, config.yoked))
        return StudyLearner(db, study_id, condition, background=False)

    learners = Learners(database, make)
    first = learners.get("st1", "fixed")
    assert learners.get("st1", "fixed") is first
    assert learners.get("st1", "plba") is not first
    assert built == [("st1", "fixed", False), ("st1", "plba", False)]
