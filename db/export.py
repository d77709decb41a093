"""Export a study's data: every table as readable rows, zipped with a codebook."""

from __future__ import annotations

import csv
import io
import json
import re
import zipfile
from collections.abc import Mapping
from typing import Any, Literal

from db.codebook import codebook_for
from db.database import Database
from db.records import NotFound

ExportFormat = Literal["csv", "jsonl"]

# Each export table: the SQL selecting the study's rows. Secrets (token hashes) and
# binary model parameters are never exported.
_QUERIES: dict[str, str] = {
    "studies": "SELECT id, name, config, created_at FROM studies WHERE id = :study",
    "participants": "SELECT id, study_id, label, consent_at, declined_at, withdrawn, created_at "
    "FROM participants WHERE study_id = :study ORDER BY created_at",
    "sessions": "SELECT s.id, s.study_id, s.participant_id, p.label AS participant_label, "
    "s.condition, s.pilot, s.seed, s.state, s.sim_time_s, s.completion_code, s.created_at, "
    "s.started_at, s.finished_at FROM sessions s JOIN participants p ON p.id = s.participant_id "
    "WHERE s.study_id = :study ORDER BY s.created_at",
    "decisions": "SELECT d.* FROM decisions d JOIN sessions s ON s.id = d.session_id "
    "WHERE s.study_id = :study ORDER BY d.session_id, d.idx",
    "queries": "SELECT q.* FROM queries q JOIN sessions s ON s.id = q.session_id "
    "WHERE s.study_id = :study ORDER BY q.asked_at",
    "feedback": "SELECT f.*, s.participant_id, p.label AS participant_label, s.condition, "
    "s.pilot, q.scene, q.sim_time_s FROM feedback f JOIN queries q ON q.id = f.query_id "
    "JOIN sessions s ON s.id = f.session_id JOIN participants p ON p.id = s.participant_id "
    "WHERE s.study_id = :study ORDER BY f.id",
    "trajectories": "SELECT t.* FROM trajectories t JOIN sessions s ON s.id = t.session_id "
    "WHERE s.study_id = :study ORDER BY t.session_id, t.sim_time_s, t.drone",
    "model_versions": "SELECT id, study_id, version, kind, condition, num_data, "
    "population_rows, metrics, created_at FROM model_versions WHERE study_id = :study "
    "ORDER BY version",
    # Withdrawn participants' condition assignments (no participant, session or label).
    "assignment_tombstones": "SELECT id, study_id, condition, pilot, assigned_at, withdrawn_at "
    "FROM assignment_tombstones WHERE study_id = :study ORDER BY id",
    "events": "SELECT * FROM events WHERE study_id = :study OR session_id IN "
    "(SELECT id FROM sessions WHERE study_id = :study) ORDER BY id",
}


def _columns(database: Database, sql: str) -> list[str]:
    with database.reading() as db:
        cursor = db.execute(f"SELECT * FROM ({sql}) LIMIT 0", {"study": ""})
        return [c[0] for c in cursor.description]


_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def neutralise(value: Any) -> Any:
    """A CSV cell that no spreadsheet runs as a formula.

    Text beginning with ``=``, ``+``, ``-``, ``@``, a tab or a carriage return gets a
    leading ``'`` (the usual CSV-injection defence), unless the whole text is a plain
    number: numbers (``-1.5``, stored as numbers or as text) are data and stay as they
    are. The JSONL export keeps every value unchanged.
    """
    if isinstance(value, str) and value.startswith(_FORMULA_START) and not _NUMBER.fullmatch(value):
        return "'" + value
    return value


def _csv(columns: list[str], rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: neutralise(v) for k, v in row.items()} for row in rows)
    return buffer.getvalue()


def _jsonl(rows: list[dict[str, Any]]) -> str:
    return "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows)


def _with_formation_names(
    columns: list[str], rows: list[dict[str, Any]], names: Mapping[float, str]
) -> tuple[list[str], list[dict[str, Any]]]:
    """Feedback ``columns`` and ``rows`` with ``pref_formation_name`` after
    ``pref_formation``: the name of the prototype whose code is nearest the answer's."""
    codes = sorted(names)

    def name_of(code: Any) -> str | None:
        if code is None:
            return None
        return names[min(codes, key=lambda c: abs(c - float(code)))]

    at = columns.index("pref_formation") + 1
    out_columns = [*columns[:at], "pref_formation_name", *columns[at:]]
    return out_columns, [{**r, "pref_formation_name": name_of(r["pref_formation"])} for r in rows]


def export_study(
    database: Database,
    study_id: str,
    fmt: ExportFormat,
    *,
    formation_names: Mapping[float, str] | None = None,
) -> bytes:
    """A zip of every table of the study in ``fmt`` plus ``codebook.json``.

    ``formation_names``: ``{code: name}`` of the formation prototypes (the caller's
    vocabulary; ``db`` imports nothing of ``sim``); with it the feedback rows carry
    ``pref_formation_name`` beside the code the model learns.

    Raises:
        NotFound: no such study.
        ValueError: ``fmt`` is not csv or jsonl.
    """
    if fmt not in ("csv", "jsonl"):
        raise ValueError(f"fmt must be 'csv' or 'jsonl', got {fmt!r}")
    if not database.query("SELECT id FROM studies WHERE id = ?", (study_id,)):
        raise NotFound(f"study {study_id!r} not found")
    if formation_names is not None and not formation_names:
        raise ValueError("formation_names must name at least one prototype")
    columns = {table: _columns(database, sql) for table, sql in _QUERIES.items()}
    tables = {table: database.query(sql, {"study": study_id}) for table, sql in _QUERIES.items()}
    if formation_names is not None:
        columns["feedback"], tables["feedback"] = _with_formation_names(
            columns["feedback"], tables["feedback"], formation_names
        )
    codebook = codebook_for(columns)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for table in _QUERIES:
            rows = tables[table]
            text = _csv(columns[table], rows) if fmt == "csv" else _jsonl(rows)
            archive.writestr(f"{table}.{fmt}", text)
        archive.writestr(
            "codebook.json",
            json.dumps({"study_id": study_id, "format": fmt, "tables": codebook}, indent=2),
        )
    return buffer.getvalue()
