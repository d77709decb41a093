"""The demo study ``python -m app`` (make run) starts with (:func:`app.__main__.demo_lines`):
made, with a demo session for its printed participant link, only when ``PLBA_SEED_DEMO``
is true (the default); that session is marked so that the export leaves it out."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import pytest

from app.__main__ import demo_lines
from app.core.config import Settings
from app.services.demo import DEMO_STUDY_NAME
from db import Database
from db.export import export_study
from db.records import find_study_by_name
from tests.conftest import settings_for

pytestmark = pytest.mark.fast


def _database(tmp_path: Path) -> Database:
    database = Database(tmp_path / "plba.sqlite")
    database.migrate()
    return database


def test_seeding_is_on_by_default() -> None:
    assert Settings.model_fields["seed_demo"].default is True


def test_without_seed_demo_nothing_is_made_and_no_link_printed(tmp_path: Path) -> None:
    database = _database(tmp_path)
    lines = demo_lines(settings_for(tmp_path).model_copy(update={"seed_demo": False}), database)
    assert not any("/s/" in line or "/join/" in line for line in lines)
    assert "PLBA_SEED_DEMO=false" in lines[0]
    assert database.query("SELECT COUNT(*) AS n FROM studies") == [{"n": 0}]
    assert database.query("SELECT COUNT(*) AS n FROM sessions") == [{"n": 0}]


def test_each_start_makes_one_demo_session_the_export_leaves_out(tmp_path: Path) -> None:
    database = _database(tmp_path)
    settings = settings_for(tmp_path).model_copy(update={"seed_demo": True})
    for _ in range(2):
        lines = demo_lines(settings, database)
        assert any(f"{settings.base_url}/s/" in line for line in lines)
    study = find_study_by_name(database, DEMO_STUDY_NAME)
    assert study is not None
    rows = database.query("SELECT demo, pilot FROM sessions WHERE study_id = ?", (study["id"],))
    assert rows == [{"demo": 1, "pilot": 0}] * 2, "one study, a demo session a start"
    for include_demo, count in ((False, 0), (True, 2)):
        archive = zipfile.ZipFile(
            io.BytesIO(export_study(database, study["id"], "jsonl", include_demo=include_demo))
        )
        for table in ("sessions", "participants"):
            assert len(archive.read(f"{table}.jsonl").splitlines()) == count, table
