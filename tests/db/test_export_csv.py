"""CSV export neutralises cells a spreadsheet would run as a formula."""

from __future__ import annotations

import csv
import io
import zipfile
from pathlib import Path

import pytest

from db import Database, records
from db.export import export_study

pytestmark = pytest.mark.fast


def _rows(archive: bytes, table: str) -> list[dict[str, str]]:
    with zipfile.ZipFile(io.BytesIO(archive)) as z:
        return list(csv.DictReader(io.StringIO(z.read(f"{table}.csv").decode("utf-8"))))


def test_formula_cells_are_neutralised_numbers_kept(tmp_path: Path) -> None:
    db = Database(tmp_path / "plba.sqlite")
    db.migrate()
    records.create_study(db, "st1", '=HYPERLINK("http://evil","x")', {})
    labels = ["=1+2", "+1+2", "-1+2", "@SUM(A1)", "\tx", "-1.5", "plain", "-x"]
    for i, label in enumerate(labels):
        records.create_session(
            db,
            session_id=f"s{i}",
            participant_id=f"p{i}",
            study_id="st1",
            participant_label=label,
            condition="plba",
            seed=-3,
            token_hash=f"h{i}",
        )
    db._conn.execute(
        "INSERT INTO trajectories (session_id, sim_time_s, drone, x_m, y_m, z_m, vx_mps,"
        " vy_mps, vz_mps) VALUES ('s0', 1.0, 0, -1.5, 2.0, 3.0, -0.25, 0.0, 0.0)"
    )
    archive = export_study(db, "st1", "csv")
    study = _rows(archive, "studies")[0]
    assert study["name"] == "'" + '=HYPERLINK("http://evil","x")'
    got = {r["id"]: r["label"] for r in _rows(archive, "participants")}
    assert [got[f"p{i}"] for i in range(len(labels))] == [
        "'=1+2",
        "'+1+2",
        "'-1+2",
        "'@SUM(A1)",
        "'\tx",
        "-1.5",
        "plain",
        "'-x",
    ]
    sessions = _rows(archive, "sessions")
    assert {s["seed"] for s in sessions} == {"-3"}, "numbers stay numbers"
    trajectory = _rows(archive, "trajectories")[0]
    assert trajectory["x_m"] == "-1.5" and trajectory["vx_mps"] == "-0.25"
    jsonl = export_study(db, "st1", "jsonl")
    with zipfile.ZipFile(io.BytesIO(jsonl)) as z:
        assert '"=1+2"' in z.read("participants.jsonl").decode(), "JSONL keeps values as they are"
    db.close()
