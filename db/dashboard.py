"""What the experimenter's dashboard reads: sessions, model versions, preferences, and
the revocation of a session's watch links."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from db.database import Database
from db.records import BEHAVIOUR_COLUMNS, NotFound, add_event, add_session_event

WATCH_REVOKED = "watch_links_revoked"
"""The event that ends every watch link of a session issued until then."""


def update_study(database: Database, study_id: str, name: str, config: dict[str, Any]) -> None:
    """Replace a study's name and configuration, as an event.

    Raises:
        NotFound: no such study.
    """
    with database.transaction() as tx:
        if not list(tx.query("SELECT id FROM studies WHERE id = ?", (study_id,))):
            raise NotFound(f"study {study_id!r} not found")
        tx.execute(
            "UPDATE studies SET name = ?, config = ? WHERE id = ?",
            (name, json.dumps(config, sort_keys=True), study_id),
        )
        add_event(tx, "study_updated", {"name": name}, study_id=study_id)


@dataclass(frozen=True)
class SessionSummary:
    """A session as the dashboard lists it: its participant and its queries by state."""

    id: str
    participant_id: str
    participant_label: str | None
    condition: str
    pilot: bool
    state: str
    sim_time_s: float
    created_at: str
    started_at: str | None
    finished_at: str | None
    answered: int
    expired: int
    pending: int


def session_rows(database: Database, study_id: str) -> list[SessionSummary]:
    """Every session of a study with its participant and query counts, newest first."""
    rows = database.query(
        "SELECT s.id, s.participant_id, p.label AS participant_label, s.condition, s.pilot, "
        "s.state, s.sim_time_s, s.created_at, s.started_at, s.finished_at, "
        "COALESCE(SUM(q.state = 'answered'), 0) AS answered, "
        "COALESCE(SUM(q.state = 'expired'), 0) AS expired, "
        "COALESCE(SUM(q.state = 'pending'), 0) AS pending "
        "FROM sessions s JOIN participants p ON p.id = s.participant_id "
        "LEFT JOIN queries q ON q.session_id = s.id "
        "WHERE s.study_id = ? GROUP BY s.id ORDER BY s.created_at DESC",
        (study_id,),
    )
    return [
        SessionSummary(
            id=str(r["id"]),
            participant_id=str(r["participant_id"]),
            participant_label=r["participant_label"],
            condition=str(r["condition"]),
            pilot=bool(r["pilot"]),
            state=str(r["state"]),
            sim_time_s=float(r["sim_time_s"]),
            created_at=str(r["created_at"]),
            started_at=r["started_at"],
            finished_at=r["finished_at"],
            answered=int(r["answered"]),
            expired=int(r["expired"]),
            pending=int(r["pending"]),
        )
        for r in rows
    ]


def participant_counts(database: Database, study_id: str) -> dict[str, int]:
    """How many participants consented, declined and withdrew."""
    rows = database.query(
        "SELECT COALESCE(SUM(consent_at IS NOT NULL AND withdrawn = 0), 0) AS consented, "
        "COALESCE(SUM(declined_at IS NOT NULL), 0) AS declined, "
        "COALESCE(SUM(withdrawn), 0) AS withdrawn FROM participants WHERE study_id = ?",
        (study_id,),
    )
    return {k: int(v) for k, v in rows[0].items()}


def model_versions(database: Database, study_id: str) -> list[dict[str, Any]]:
    """The study's model versions, oldest first, with their metrics decoded."""
    rows = database.query(
        "SELECT version, kind, num_data, metrics, created_at FROM model_versions "
        "WHERE study_id = ? ORDER BY version",
        (study_id,),
    )
    return [{**r, "metrics": json.loads(r["metrics"])} for r in rows]


def learning_curve(versions: list[dict[str, Any]]) -> list[tuple[str, int, float]]:
    """``(condition, feedback count, error before learning it)`` per version that has one.

    The error is the range-scaled mean squared difference between the model's
    prediction and the answer it then learned (what the learner stores); each
    condition's learner counts its own answers.
    """
    return [
        (str(v["metrics"].get("condition", "plba")), int(v["num_data"]), float(error))
        for v in versions
        if isinstance(error := v["metrics"].get("error_before"), int | float)
    ]


def preference_table(database: Database, study_id: str) -> list[dict[str, Any]]:
    """Mean and variance of the preferred behaviour per environment type (paper Fig. 4).

    Built from the answers of the study's non-withdrawn participants in real (not
    pilot) sessions; one row per scene type with ``n`` answers, ``mean`` and
    ``var`` (population variance, unit squared) per behaviour.
    """
    columns = ", ".join(
        f"AVG(f.pref_{n}) AS mean_{n}, AVG(f.pref_{n} * f.pref_{n}) AS sq_{n}"
        for n in BEHAVIOUR_COLUMNS
    )
    rows = database.query(
        f"SELECT q.scene, COUNT(*) AS n, {columns} FROM feedback f "
        "JOIN queries q ON q.id = f.query_id JOIN sessions s ON s.id = f.session_id "
        "JOIN participants p ON p.id = s.participant_id "
        "WHERE s.study_id = ? AND p.withdrawn = 0 AND s.pilot = 0 "
        "GROUP BY q.scene ORDER BY q.scene",
        (study_id,),
    )
    table = []
    for r in rows:
        mean = {n: float(r[f"mean_{n}"]) for n in BEHAVIOUR_COLUMNS}
        var = {n: max(float(r[f"sq_{n}"]) - mean[n] ** 2, 0.0) for n in BEHAVIOUR_COLUMNS}
        table.append({"scene": r["scene"], "n": int(r["n"]), "mean": mean, "var": var})
    return table


def revoke_watch_links(database: Database, session_id: str, revoked_at: int) -> None:
    """End every watch link of the session issued at or before ``revoked_at`` (Unix s).

    Raises:
        NotFound: no such session.
    """
    add_session_event(database, session_id, WATCH_REVOKED, {"revoked_at": revoked_at})


def watch_links_revoked_at(database: Database, session_id: str) -> int | None:
    """When the session's watch links were last revoked (Unix s), None if never."""
    rows = database.query(
        "SELECT payload FROM events WHERE session_id = ? AND kind = ? ORDER BY id DESC LIMIT 1",
        (session_id, WATCH_REVOKED),
    )
    return int(json.loads(rows[0]["payload"])["revoked_at"]) if rows else None
