"""The export as data a researcher can use (issue #21): every entry of the ``features``
and ``descriptors`` lists named in the codebook, times rounded to their resolution,
the missions' coverage, victims and collisions as columns of ``sessions``, every query
event naming its study, and the demo sessions left out unless asked for (migration 7)."""

from __future__ import annotations

import csv
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import pytest

from db import Database, records
from db import database as database_module
from db import live_loop as store
from db.codebook import Element
from db.export import SIM_TIME_DECIMALS, export_study
from tests.db.conftest import BEHAVIOUR, add_session, answered, open_query, study_database

pytestmark = pytest.mark.fast

NOISY_S = 130.99999999999554
"""A simulated time as adding up control periods leaves it."""

ELEMENTS: dict[str, list[Element]] = {
    "features": [
        {"name": "speed_mps", "unit": "m/s", "meaning": "mean drone speed"},
        {"name": "progress", "unit": "1", "meaning": "share covered"},
    ],
    "descriptors": [
        {"name": "tree_frac_20m", "unit": "1", "meaning": "trees near"},
        {"name": "clearance_5m_m", "unit": "m", "meaning": "clearance"},
    ],
}
"""Entries as long as the tests' lists (tests/db/conftest.py stores two of each)."""


class Export:
    """One export of study ``st1``: its tables' rows (as text in CSV) and codebook."""

    def __init__(self, database: Database, fmt: str, **options: Any) -> None:
        self.fmt = fmt
        self.archive = zipfile.ZipFile(io.BytesIO(export_study(database, "st1", fmt, **options)))  # type: ignore[arg-type]
        self.codebook = json.loads(self.archive.read("codebook.json"))

    def rows(self, table: str) -> list[dict[str, Any]]:
        text = self.archive.read(f"{table}.{self.fmt}").decode()
        if self.fmt == "csv":
            return list(csv.DictReader(io.StringIO(text)))
        return [json.loads(line) for line in text.splitlines()]


def _decision(idx: int, sim_time_s: float) -> dict[str, Any]:
    return {
        "idx": idx,
        "sim_time_s": sim_time_s,
        "scene": "park",
        "descriptors": [0.3, -0.1],
        "features": [4.0, 0.5],
        "pred": BEHAVIOUR,
        "var": (1, 1, 1, 1, 1),
        "var_norm_max": 0.5,
        "asked": False,
        "adj": BEHAVIOUR,
        "formation": "wedge",
        "loss": None,
        "region_area_m2": 100.0,
    }


def _metrics(
    coverage_pct: float, victims: int, collisions: int, sim_time_s: float
) -> dict[str, Any]:
    return {
        "coverage_pct": coverage_pct,
        "victims_detected": victims,
        "victims_total": 6,
        "collisions": collisions,
        "min_clearance_m": None,
        "sim_time_s": sim_time_s,
        "decisions": 3,
    }


@pytest.fixture
def database() -> Database:
    db = study_database()
    add_session(db, "s1", label="P-1")
    store.add_decision(db, "s1", _decision(0, NOISY_S))
    store.add_trajectory(
        db,
        "s1",
        [
            {"sim_time_s": NOISY_S, "drone": 0, "x_m": 1.0, "y_m": 2.0, "z_m": 3.0}
            | {"vx_mps": 0.0, "vy_mps": 0.0, "vz_mps": 0.0}
        ],
    )
    records.update_sim_time(db, "s1", NOISY_S)
    answered(db, "q1", "s1")
    with db.transaction() as tx:
        tx.execute("UPDATE feedback SET response_time_s = 2.0000004999")
    records.add_session_event(db, "s1", "mission_metrics", _metrics(12.5, 1, 0, 60.04999999))
    records.add_session_event(db, "s1", "mission_metrics", _metrics(40.25, 3, 2, NOISY_S))
    add_session(db, "s2", label="P-2")
    return db


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_the_codebook_names_every_entry_of_the_lists(database: Database, fmt: str) -> None:
    export = Export(database, fmt, elements=ELEMENTS)
    tables = export.codebook["tables"]
    for table in ("decisions", "queries"):
        for column, listed in ELEMENTS.items():
            entry = tables[table][column]
            assert entry["elements"] == [{"index": i, **e} for i, e in enumerate(listed)]
            assert "elements" in entry["meaning"]
            for row in export.rows(table):
                assert len(json.loads(row[column])) == len(entry["elements"]), (table, column)
    assert "elements" not in tables["decisions"]["scene"]
    # Without the caller's names the lists stay documented as lists.
    assert "elements" not in Export(database, fmt).codebook["tables"]["decisions"]["features"]


def test_elements_of_another_column_are_refused(database: Database) -> None:
    with pytest.raises(ValueError, match="elements names"):
        export_study(database, "st1", "csv", elements={"scene": []})


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_times_are_rounded_on_export_not_in_the_database(database: Database, fmt: str) -> None:
    export = Export(database, fmt)

    def number(row: dict[str, Any], column: str) -> float:
        return float(row[column])

    (session, _) = export.rows("sessions")
    assert number(session, "sim_time_s") == 131.0
    assert [number(r, "sim_time_s") for r in export.rows("decisions")] == [131.0]
    assert [number(r, "sim_time_s") for r in export.rows("trajectories")] == [131.0]
    assert [number(r, "sim_time_s") for r in export.rows("queries")] == [1.0]
    assert [number(r, "response_time_s") for r in export.rows("feedback")] == [2.0]
    metrics = [
        json.loads(e["payload"]) for e in export.rows("events") if e["kind"] == "mission_metrics"
    ]
    assert [m["sim_time_s"] for m in metrics] == [60.05, 131.0]
    if fmt == "csv":
        assert "0.99999" not in export.archive.read("sessions.csv").decode()
    assert round(NOISY_S, SIM_TIME_DECIMALS) == 131.0
    # The stored values are left as they were computed.
    assert database.query("SELECT sim_time_s FROM decisions")[0]["sim_time_s"] == NOISY_S
    assert records.get_session(database, "s1")["sim_time_s"] == NOISY_S


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_sessions_carry_their_missions_latest_measures(database: Database, fmt: str) -> None:
    export = Export(database, fmt)
    by_id = {r["id"]: r for r in export.rows("sessions")}
    columns = ("coverage_pct", "victims_detected", "victims_total", "collisions")
    measured = [str(by_id["s1"][c]) for c in (*columns, "metrics_sim_time_s")]
    assert measured == ["40.25", "3", "6", "2", "131.0"]
    empty = "" if fmt == "csv" else None
    assert [by_id["s2"][c] for c in columns] == [empty] * 4, "no mission ended: no measures"
    tables = export.codebook["tables"]["sessions"]
    assert tables["coverage_pct"]["unit"] == "%"
    assert {*columns, "metrics_sim_time_s"} <= set(tables)


def test_query_events_name_their_study(database: Database) -> None:
    open_query(database, "q2", "s2")
    open_query(database, "q3", "s2")
    assert store.expire_query(database, "s2", "q2")
    assert store.withdraw_query(database, "s2", "q3")
    rows = database.query(
        "SELECT kind, study_id FROM events WHERE kind IN ('query_expired', 'query_withdrawn') "
        "ORDER BY id"
    )
    assert rows == [
        {"kind": "query_expired", "study_id": "st1"},
        {"kind": "query_withdrawn", "study_id": "st1"},
    ]


def _with_demo(database: Database) -> Database:
    add_session(database, "demo-s", participant_id="demo-p", label="demo")
    with database.transaction() as tx:
        tx.execute("UPDATE sessions SET demo = 1 WHERE id = 'demo-s'")
    answered(database, "q-demo", "demo-s")
    store.add_decision(database, "demo-s", _decision(0, 1.0))
    return database


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_demo_sessions_are_left_out_unless_asked_for(database: Database, fmt: str) -> None:
    _with_demo(database)
    demo_rows = {
        "participants": ("id", "demo-p"),
        "sessions": ("id", "demo-s"),
        "decisions": ("session_id", "demo-s"),
        "queries": ("session_id", "demo-s"),
        "feedback": ("session_id", "demo-s"),
        "events": ("session_id", "demo-s"),
    }
    default = Export(database, fmt)
    assert default.codebook["include_demo"] is False
    for table, (key, value) in demo_rows.items():
        assert value not in {str(r[key]) for r in default.rows(table)}, table
    assert {r["id"] for r in default.rows("sessions")} == {"s1", "s2"}
    every = Export(database, fmt, include_demo=True)
    assert every.codebook["include_demo"] is True
    for table, (key, value) in demo_rows.items():
        assert value in {str(r[key]) for r in every.rows(table)}, table
    flags = {r["id"]: str(r["demo"]) for r in every.rows("sessions")}
    assert flags == {"s1": "0", "s2": "0", "demo-s": "1"}
    assert {str(r["demo"]) for r in every.rows("feedback")} == {"0", "1"}
    for table in ("sessions", "feedback"):
        assert every.codebook["tables"][table]["demo"]["range"] == "0|1"


def test_a_demo_session_is_stored_as_such() -> None:
    db = study_database()
    records.create_session_in_turn(
        db,
        session_id="d1",
        participant_id="p1",
        study_id="st1",
        participant_label="demo",
        conditions=["plba"],
        seed=1,
        token_hash="h",
        demo=True,
    )
    assert records.get_session(db, "d1")["demo"] == 1
    (created,) = db.query("SELECT payload FROM events WHERE kind = 'session_created'")
    assert json.loads(created["payload"])["demo"] is True
    add_session(db, "s1")
    assert records.get_session(db, "s1")["demo"] == 0


def test_version_6_database_gains_the_demo_flag_and_its_events_their_study(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before version 7 the sessions `python -m app` made for its link were not marked,
    and expired and withdrawn queries' events had no study: the migration marks the
    one and fills in the other, and touches nothing else."""
    path = tmp_path / "old.sqlite"
    bundled = database_module._migrations()
    with monkeypatch.context() as patch:
        patch.setattr(database_module, "_migrations", lambda: [m for m in bundled if m[0] <= 6])
        old = Database(path)
        assert old.migrate() == 6
        records.create_study(old, "demo", "Demo: flooded town", {})
        records.create_study(old, "other", "Another study", {})
        with old.transaction() as tx:
            for i, (study, label) in enumerate(
                [("demo", "demo"), ("demo", "P-1"), ("other", "demo")]
            ):
                tx.execute(
                    "INSERT INTO participants (id, study_id, label, withdrawn, created_at) "
                    "VALUES (?, ?, ?, 0, '2026-01-01T00:00:00+00:00')",
                    (f"p{i}", study, label),
                )
                tx.execute(
                    "INSERT INTO sessions (id, study_id, participant_id, condition, seed, "
                    "token_hash, state, created_at) VALUES (?, ?, ?, 'plba', 3, ?, 'created', "
                    "'2026-01-01T00:00:00+00:00')",
                    (f"s{i}", study, f"p{i}", f"h{i}"),
                )
            tx.execute(
                "INSERT INTO events (at, study_id, session_id, kind, payload) VALUES "
                "('2026-01-01T00:00:00+00:00', NULL, 's1', 'query_expired', '{}'), "
                "('2026-01-01T00:00:00+00:00', NULL, NULL, 'orphan', '{}')"
            )
        old.close()

    upgraded = Database(path)
    assert upgraded.migrate() == max(m[0] for m in bundled) >= 7
    demo = {r["id"]: r["demo"] for r in upgraded.query("SELECT id, demo FROM sessions")}
    assert demo == {"s0": 1, "s1": 0, "s2": 0}
    events = upgraded.query(
        "SELECT kind, study_id FROM events WHERE kind IN ('query_expired', 'orphan')"
    )
    assert sorted((e["kind"], e["study_id"]) for e in events) == [
        ("orphan", None),
        ("query_expired", "demo"),
    ]
    upgraded.close()
