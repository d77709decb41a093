"""Export a study's data: every table as readable rows, zipped with a codebook."""

from __future__ import annotations

import csv
import io
import json
import re
import zipfile
from collections.abc import Mapping, Sequence
from typing import Any, Final, Literal

from db.codebook import VECTOR_COLUMNS, Element, codebook_for
from db.database import Database
from db.records import NotFound

ExportFormat = Literal["csv", "jsonl"]

# Each export table: the SQL selecting the study's rows. Secrets (token hashes) and
# binary model parameters are never exported. ``:demo`` is 1 when the demo sessions
# (``sessions.demo``) and their participants' rows are exported too, else 0.
_REAL = "(:demo = 1 OR s.demo = 0)"
_MISSION = (
    "json_extract(m.payload, '$.coverage_pct') AS coverage_pct, "
    "json_extract(m.payload, '$.victims_detected') AS victims_detected, "
    "json_extract(m.payload, '$.victims_total') AS victims_total, "
    "json_extract(m.payload, '$.collisions') AS collisions, "
    "json_extract(m.payload, '$.sim_time_s') AS metrics_sim_time_s"
)
"""A session's objective measures: those of its latest ``mission_metrics`` event (written
when its mission ends or is stopped; cumulative over a mission continued after a pause)."""
_QUERIES: dict[str, str] = {
    "studies": "SELECT id, name, config, created_at FROM studies WHERE id = :study",
    "participants": "SELECT id, study_id, label, consent_at, declined_at, withdrawn, created_at "
    "FROM participants WHERE study_id = :study AND (:demo = 1 OR id NOT IN "
    "(SELECT participant_id FROM sessions WHERE demo = 1)) ORDER BY created_at",
    "sessions": "SELECT s.id, s.study_id, s.participant_id, p.label AS participant_label, "
    "s.condition, s.pilot, s.demo, s.seed, s.state, s.sim_time_s, s.completion_code, "
    f"s.created_at, s.started_at, s.finished_at, {_MISSION} FROM sessions s "
    "JOIN participants p ON p.id = s.participant_id LEFT JOIN events m ON m.id = "
    "(SELECT MAX(e.id) FROM events e WHERE e.session_id = s.id AND e.kind = 'mission_metrics') "
    f"WHERE s.study_id = :study AND {_REAL} ORDER BY s.created_at",
    "decisions": "SELECT d.* FROM decisions d JOIN sessions s ON s.id = d.session_id "
    f"WHERE s.study_id = :study AND {_REAL} ORDER BY d.session_id, d.idx",
    "queries": "SELECT q.* FROM queries q JOIN sessions s ON s.id = q.session_id "
    f"WHERE s.study_id = :study AND {_REAL} ORDER BY q.asked_at",
    "feedback": "SELECT f.*, s.participant_id, p.label AS participant_label, s.condition, "
    "s.pilot, s.demo, q.scene, q.sim_time_s FROM feedback f JOIN queries q ON q.id = f.query_id "
    "JOIN sessions s ON s.id = f.session_id JOIN participants p ON p.id = s.participant_id "
    f"WHERE s.study_id = :study AND {_REAL} ORDER BY f.id",
    "trajectories": "SELECT t.* FROM trajectories t JOIN sessions s ON s.id = t.session_id "
    f"WHERE s.study_id = :study AND {_REAL} ORDER BY t.session_id, t.sim_time_s, t.drone",
    "model_versions": "SELECT id, study_id, version, kind, condition, num_data, "
    "population_rows, metrics, created_at FROM model_versions WHERE study_id = :study "
    "ORDER BY version",
    # Withdrawn participants' condition assignments (no participant, session or label).
    "assignment_tombstones": "SELECT id, study_id, condition, pilot, assigned_at, withdrawn_at "
    "FROM assignment_tombstones WHERE study_id = :study ORDER BY id",
    "events": "SELECT * FROM events WHERE (study_id = :study OR session_id IN "
    "(SELECT id FROM sessions WHERE study_id = :study)) AND (:demo = 1 OR session_id IS NULL "
    "OR session_id NOT IN (SELECT id FROM sessions WHERE demo = 1)) ORDER BY id",
}

SIM_TIME_DECIMALS: Final = 3
"""Decimals the export keeps of a simulated time (``sim_time_s``, ``metrics_sim_time_s``,
and ``sim_time_s`` in an event's payload): 1 ms. A mission advances in control periods
of 1 / 20 Hz = 0.05 s, so every simulated time is a whole number of milliseconds and the
rounding drops only the float noise of adding them up (130.99999999999554 s is 131.0 s);
the database keeps the values as they were computed."""
WALL_TIME_DECIMALS: Final = 6
"""Decimals the export keeps of a wall-clock duration (``response_time_s``): 1 µs, the
resolution of the stored timestamps it is the difference of."""
_ROUNDED: Final[dict[str, int]] = {
    "sim_time_s": SIM_TIME_DECIMALS,
    "metrics_sim_time_s": SIM_TIME_DECIMALS,
    "response_time_s": WALL_TIME_DECIMALS,
}


def _rounded(table: str, row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with its times rounded to their resolution (:data:`_ROUNDED`)."""
    out = {
        k: round(v, _ROUNDED[k]) if k in _ROUNDED and isinstance(v, float) else v
        for k, v in row.items()
    }
    if table == "events" and isinstance(row.get("payload"), str):
        try:
            payload = json.loads(row["payload"])
        except ValueError:
            return out
        if isinstance(payload, dict) and isinstance(payload.get("sim_time_s"), float):
            payload["sim_time_s"] = round(payload["sim_time_s"], SIM_TIME_DECIMALS)
            out["payload"] = json.dumps(payload, sort_keys=True)
    return out


def _columns(database: Database, sql: str) -> list[str]:
    with database.reading() as db:
        cursor = db.execute(f"SELECT * FROM ({sql}) LIMIT 0", {"study": "", "demo": 0})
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
    elements: Mapping[str, Sequence[Element]] | None = None,
    include_demo: bool = False,
) -> bytes:
    """A zip of every table of the study in ``fmt`` plus ``codebook.json``.

    Times are rounded to their resolution (:data:`SIM_TIME_DECIMALS`,
    :data:`WALL_TIME_DECIMALS`); ``sessions`` carries each session's coverage,
    victims and collisions (its latest ``mission_metrics`` event).

    Args:
        formation_names: ``{code: name}`` of the formation prototypes (the caller's
            vocabulary; ``db`` imports nothing of ``sim``); with it the feedback rows
            carry ``pref_formation_name`` beside the code the model learns.
        elements: what each entry of the JSON-list columns ``features`` and
            ``descriptors`` is (``{column: [element, ...]}`` in the lists' order, the
            caller's vocabulary); the codebook lists them under the column's
            ``elements``.
        include_demo: export the demo sessions (``sessions.demo``, the one
            ``python -m app`` makes for its printed link) and their participants'
            rows too; by default they are left out.

    Raises:
        NotFound: no such study.
        ValueError: ``fmt`` is not csv or jsonl, or ``elements`` names another column.
    """
    if fmt not in ("csv", "jsonl"):
        raise ValueError(f"fmt must be 'csv' or 'jsonl', got {fmt!r}")
    unknown = sorted(set(elements or {}) - set(VECTOR_COLUMNS))
    if unknown:
        raise ValueError(f"elements names {unknown}, not one of {list(VECTOR_COLUMNS)}")
    if not database.query("SELECT id FROM studies WHERE id = ?", (study_id,)):
        raise NotFound(f"study {study_id!r} not found")
    if formation_names is not None and not formation_names:
        raise ValueError("formation_names must name at least one prototype")
    columns = {table: _columns(database, sql) for table, sql in _QUERIES.items()}
    params = {"study": study_id, "demo": int(bool(include_demo))}
    tables = {
        table: [_rounded(table, r) for r in database.query(sql, params)]
        for table, sql in _QUERIES.items()
    }
    if formation_names is not None:
        columns["feedback"], tables["feedback"] = _with_formation_names(
            columns["feedback"], tables["feedback"], formation_names
        )
    codebook = codebook_for(columns, elements)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for table in _QUERIES:
            rows = tables[table]
            text = _csv(columns[table], rows) if fmt == "csv" else _jsonl(rows)
            archive.writestr(f"{table}.{fmt}", text)
        archive.writestr(
            "codebook.json",
            json.dumps(
                {
                    "study_id": study_id,
                    "format": fmt,
                    "include_demo": bool(include_demo),
                    "tables": codebook,
                },
                indent=2,
            ),
        )
    return buffer.getvalue()
