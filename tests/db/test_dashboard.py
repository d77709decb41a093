"""Dashboard queries and the participant's records: preference table, learning curve,
session rows, consent and decline, withdrawal."""

from __future__ import annotations

import json

import pytest

from db import Database, NotFound, dashboard, participation, records
from db import live_loop as store
from tests.db.conftest import add_session, answered, study_database

pytestmark = pytest.mark.fast


@pytest.fixture
def database() -> Database:
    db = study_database()
    add_session(db, "s1", participant_id="p1", label="P-1")
    add_session(db, "s2", participant_id="p2", label="P-2")
    answered(db, "q1", "s1", scene="park", height=20.0)
    answered(db, "q2", "s2", scene="park", height=40.0)
    answered(db, "q3", "s2", scene="river", height=60.0)
    return db


def test_preference_table_is_mean_and_variance_per_scene(database: Database) -> None:
    table = {r["scene"]: r for r in dashboard.preference_table(database, "st1")}
    assert table["park"]["n"] == 2
    assert table["park"]["mean"]["height"] == pytest.approx(30.0)
    assert table["park"]["var"]["height"] == pytest.approx(100.0)
    assert table["river"]["var"]["height"] == pytest.approx(0.0)


def test_session_rows_count_queries(database: Database) -> None:
    rows = {r.id: r for r in dashboard.session_rows(database, "st1")}
    assert (rows["s1"].answered, rows["s2"].answered) == (1, 2)
    assert rows["s2"].participant_label == "P-2"


def test_learning_curve_keeps_versions_with_an_error(database: Database) -> None:
    for num_data, metrics in ((2, {"condition": "plba"}), (3, {"error_before": 0.2})):
        store.add_model_version(
            database, study_id="st1", kind="update", num_data=num_data, metrics=metrics, params=None
        )
    versions = dashboard.model_versions(database, "st1")
    assert [v["version"] for v in versions] == [1, 2]
    assert dashboard.learning_curve(versions) == [("plba", 3, 0.2)]


def test_consent_decline_and_label_lookup(database: Database) -> None:
    participation.record_consent(database, "s1")
    participation.record_decline(database, "st1", "p9", "P-9")
    counts = dashboard.participant_counts(database, "st1")
    assert counts == {"consented": 1, "declined": 1, "withdrawn": 0}
    found = participation.find_session_by_label(database, "st1", "P-2")
    assert found is not None and found["id"] == "s2"
    participation.replace_token_hash(database, "s2", "new-hash")
    assert records.find_session_by_token_hash(database, "hash-s2") is None
    with pytest.raises(NotFound):
        participation.record_consent(database, "s_missing")


def test_withdrawal_deletes_every_row_of_the_participant_only(database: Database) -> None:
    store.add_trajectory(
        database,
        "s2",
        [
            {
                "sim_time_s": 0.0,
                "drone": 0,
                "x_m": 0,
                "y_m": 0,
                "z_m": 0,
                "vx_mps": 0,
                "vy_mps": 0,
                "vz_mps": 0,
            }
        ],
    )
    deleted = participation.withdraw_participant(database, "p2")
    assert deleted["feedback"] == 2 and deleted["sessions"] == 1 and deleted["trajectories"] == 1
    for table in ("feedback", "queries", "trajectories", "events"):
        assert not database.query(f"SELECT 1 FROM {table} WHERE session_id = 's2'"), table
    assert not database.query("SELECT 1 FROM sessions WHERE id = 's2'")
    assert len(database.query("SELECT 1 FROM feedback WHERE session_id = 's1'")) == 1
    stub = database.query("SELECT label, withdrawn FROM participants WHERE id = 'p2'")[0]
    assert stub == {"label": None, "withdrawn": 1}
    (audit,) = database.query("SELECT payload FROM events WHERE kind = 'participant_withdrawn'")
    assert json.loads(audit["payload"])["participant_id"] == "p2"
    assert participation.find_session_by_label(database, "st1", "P-2") is None
    with pytest.raises(NotFound):
        participation.withdraw_participant(database, "p_missing")
