"""Each decision and query records the model version that served it (the id of its
``model_versions`` row), in the database, in both export formats and in the codebook."""

from __future__ import annotations

import csv
import io
import json
import zipfile

import pytest

from db import Database, export
from db import live_loop as store
from tests.db.conftest import BEHAVIOUR, add_session, open_query, study_database

pytestmark = pytest.mark.fast


@pytest.fixture
def database() -> Database:
    db = study_database()
    add_session(db, "s1", participant_id="p1")
    return db


@pytest.fixture
def served(database: Database) -> int:
    """A checkpoint of st1, and one decision and query of s1 it served; its row id."""
    version_id = store.add_model_version(
        database,
        study_id="st1",
        kind="fit",
        num_data=6,
        metrics={},
        params=b"model",
        condition="plba",
        population_rows=6,
    )
    store.add_decision(
        database,
        "s1",
        {
            "idx": 0,
            "sim_time_s": 1.0,
            "scene": "park",
            "descriptors": [0.1],
            "features": [0.2],
            "pred": BEHAVIOUR,
            "var": (1, 1, 1, 1, 1),
            "var_norm_max": 1.0,
            "asked": True,
            "adj": BEHAVIOUR,
            "formation": "ring",
            "loss": None,
            "region_area_m2": 10.0,
        },
        model_version=version_id,
    )
    store.open_query(
        database,
        query_id="q1",
        session_id="s1",
        study_id="st1",
        decision_idx=0,
        sim_time_s=1.0,
        scene="park",
        descriptors=[0.1],
        features=[0.2],
        current=BEHAVIOUR,
        predicted=BEHAVIOUR,
        variance=(1, 1, 1, 1, 1),
        deadline_at="2099-01-01T00:00:00+00:00",
        model_version=version_id,
    )
    return version_id


def test_the_version_that_served_is_stored(database: Database, served: int) -> None:
    (decision,) = database.query("SELECT model_version FROM decisions")
    (query,) = database.query("SELECT model_version FROM queries")
    assert decision["model_version"] == query["model_version"] == served
    (row,) = database.query("SELECT * FROM model_versions WHERE id = ?", (served,))
    assert (row["condition"], row["population_rows"]) == ("plba", 6)


def test_the_prior_serves_as_no_version(database: Database) -> None:
    add_session(database, "s9", participant_id="p9", condition="fixed")
    open_query(database, "q9", "s9")
    assert database.query("SELECT model_version FROM queries WHERE id = 'q9'") == [
        {"model_version": None}
    ]


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_the_export_and_codebook_carry_the_version(
    database: Database, served: int, fmt: str
) -> None:
    archive = zipfile.ZipFile(io.BytesIO(export.export_study(database, "st1", fmt)))

    def rows(table: str) -> list[dict[str, object]]:
        text = archive.read(f"{table}.{fmt}").decode()
        if fmt == "csv":
            return list(csv.DictReader(io.StringIO(text)))
        return [json.loads(line) for line in text.splitlines()]

    assert [str(r["model_version"]) for r in rows("decisions")] == [str(served)]
    assert [str(r["model_version"]) for r in rows("queries")] == [str(served)]
    versions = rows("model_versions")
    assert [str(v["id"]) for v in versions] == [str(served)]
    assert "params" not in versions[0]
    assert (versions[0]["condition"], str(versions[0]["population_rows"])) == ("plba", "6")
    tables = json.loads(archive.read("codebook.json"))["tables"]
    for table in ("decisions", "queries"):
        assert "model_versions.id" in tables[table]["model_version"]["range"]
    assert {"condition", "population_rows"} <= set(tables["model_versions"])
