"""What the live loop records: decision points, queries, feedback, trajectories and
model versions (imported as ``store`` by the services that write them)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import sqlite_utils

from db.database import Database, utc_now
from db.records import NotFound, add_event, behaviour_columns


class QueryConflict(RuntimeError):
    """The query cannot be answered: it is expired, answered, or not this session's."""


def add_decision(
    database: Database,
    session_id: str,
    decision: dict[str, Any],
    *,
    model_version: int | None = None,
) -> None:
    """Store one decision point, predicted by the model ``model_version`` (the id of
    its ``model_versions`` row; ``None``: the prior or a condition without a model).

    ``decision`` has ``idx``, ``sim_time_s``, ``scene``, ``descriptors`` and
    ``features`` (lists), ``pred``, ``var``, ``adj`` (five values each),
    ``var_norm_max``, ``asked``, ``held`` (the target was a held answer),
    ``formation``, ``loss`` and ``region_area_m2``; optionally ``formation_wanted`` and
    ``override`` (why what was flown is not what the target asked for).
    """
    row = {
        "session_id": session_id,
        "idx": int(decision["idx"]),
        "sim_time_s": float(decision["sim_time_s"]),
        "scene": str(decision["scene"]),
        "features": json.dumps([float(v) for v in decision["features"]]),
        "descriptors": json.dumps([float(v) for v in decision["descriptors"]]),
        "target_held": int(bool(decision.get("held", False))),
        "segment_idx": decision.get("segment_idx"),
        **behaviour_columns("pred", decision["pred"]),
        **behaviour_columns("var", decision["var"]),
        "var_norm_max": float(decision["var_norm_max"]),
        "asked": int(bool(decision["asked"])),
        **behaviour_columns("adj", decision["adj"]),
        "formation": str(decision["formation"]),
        "formation_wanted": decision.get("formation_wanted"),
        "override": decision.get("override"),
        "loss": None if decision["loss"] is None else float(decision["loss"]),
        "region_area_m2": float(decision["region_area_m2"]),
        "model_version": model_version,
        "created_at": utc_now(),
    }
    with database.transaction() as tx:
        tx.table("decisions").insert(row)


def next_decision_idx(database: Database, session_id: str) -> int:
    """The number the session's next decision point gets (0 for a new session; past the
    last stored one for a session whose mission starts again after a restart)."""
    rows = database.query(
        "SELECT COALESCE(MAX(idx) + 1, 0) AS n FROM decisions WHERE session_id = ?",
        (session_id,),
    )
    return int(rows[0]["n"])


def open_query(
    database: Database,
    *,
    query_id: str,
    session_id: str,
    study_id: str,
    decision_idx: int,
    sim_time_s: float,
    scene: str,
    descriptors: Sequence[float],
    features: Sequence[float],
    current: Sequence[float],
    predicted: Sequence[float],
    variance: Sequence[float],
    deadline_at: str,
    model_version: int | None = None,
) -> None:
    """Record a newly raised query as pending; ``model_version`` as in :func:`add_decision`."""
    with database.transaction() as tx:
        tx.table("queries").insert(
            {
                "id": query_id,
                "session_id": session_id,
                "decision_idx": int(decision_idx),
                "state": "pending",
                "scene": scene,
                "features": json.dumps([float(v) for v in features]),
                "descriptors": json.dumps([float(v) for v in descriptors]),
                **behaviour_columns("cur", list(current)),
                **behaviour_columns("pred", list(predicted)),
                **behaviour_columns("var", list(variance)),
                "asked_at": utc_now(),
                "deadline_at": deadline_at,
                "answered_at": None,
                "expired_at": None,
                "sim_time_s": float(sim_time_s),
                "model_version": model_version,
            }
        )
        add_event(
            tx, "query_raised", {"query_id": query_id}, study_id=study_id, session_id=session_id
        )


def get_query(database: Database, query_id: str) -> dict[str, Any]:
    rows = database.query("SELECT * FROM queries WHERE id = ?", (query_id,))
    if not rows:
        raise NotFound(f"query {query_id!r} not found")
    return {**rows[0], "features": json.loads(rows[0]["features"])}


@dataclass(frozen=True)
class QueryCounts:
    """A session's queries by state."""

    answered: int = 0
    expired: int = 0
    pending: int = 0
    withdrawn: int = 0


def query_counts(database: Database, session_id: str) -> QueryCounts:
    """How many of the session's queries are answered, expired, pending and withdrawn."""
    rows = database.query(
        "SELECT state, COUNT(*) AS n FROM queries WHERE session_id = ? GROUP BY state",
        (session_id,),
    )
    by_state = {str(r["state"]): int(r["n"]) for r in rows}
    return QueryCounts(
        answered=by_state.get("answered", 0),
        expired=by_state.get("expired", 0),
        pending=by_state.get("pending", 0),
        withdrawn=by_state.get("withdrawn", 0),
    )


def pending_query(database: Database, session_id: str) -> dict[str, Any] | None:
    rows = database.query(
        "SELECT * FROM queries WHERE session_id = ? AND state = 'pending' "
        "ORDER BY asked_at DESC LIMIT 1",
        (session_id,),
    )
    return {**rows[0], "features": json.loads(rows[0]["features"])} if rows else None


def answer_query(
    database: Database,
    *,
    session_id: str,
    query_id: str,
    ratings: dict[str, int],
    preferred: Sequence[float],
    source: Literal["rest", "viewer"],
    response_time_s: float,
) -> None:
    """Store feedback and mark the query answered, atomically.

    Raises:
        QueryConflict: the query is not pending or belongs to another session.
    """
    with database.transaction() as tx:
        rows = list(tx.query("SELECT session_id, state FROM queries WHERE id = ?", (query_id,)))
        if not rows or rows[0]["session_id"] != session_id:
            raise QueryConflict(f"query {query_id!r} is not a query of this session")
        if rows[0]["state"] != "pending":
            raise QueryConflict(f"query {query_id!r} is {rows[0]['state']}, not pending")
        now = utc_now()
        tx.execute(
            "UPDATE queries SET state = 'answered', answered_at = ? WHERE id = ?",
            (now, query_id),
        )
        tx.table("feedback").insert(
            {
                "query_id": query_id,
                "session_id": session_id,
                "quality": int(ratings["quality"]),
                "progress": int(ratings["progress"]),
                "safety": int(ratings["safety"]),
                **behaviour_columns("pref", list(preferred)),
                "response_time_s": float(response_time_s),
                "source": source,
                "created_at": now,
            }
        )
        study = list(tx.query("SELECT study_id FROM sessions WHERE id = ?", (session_id,)))
        add_event(
            tx,
            "query_answered",
            {"query_id": query_id, "source": source},
            study_id=study[0]["study_id"] if study else None,
            session_id=session_id,
        )


def _study_of(tx: sqlite_utils.Database, session_id: str) -> str | None:
    """The study of ``session_id`` (None for an unknown session), inside ``tx``."""
    rows = list(tx.query("SELECT study_id FROM sessions WHERE id = ?", (session_id,)))
    return str(rows[0]["study_id"]) if rows else None


def expire_query(database: Database, session_id: str, query_id: str) -> bool:
    """Mark a pending query expired; False when it was answered first."""
    with database.transaction() as tx:
        cursor = tx.execute(
            "UPDATE queries SET state = 'expired', expired_at = ? "
            "WHERE id = ? AND session_id = ? AND state = 'pending'",
            (utc_now(), query_id, session_id),
        )
        if cursor.rowcount == 0:
            return False
        add_event(
            tx,
            "query_expired",
            {"query_id": query_id},
            study_id=_study_of(tx, session_id),
            session_id=session_id,
        )
        return True


def withdraw_query(database: Database, session_id: str, query_id: str) -> bool:
    """Mark a pending query withdrawn (its mission stopped before a person could answer
    it: paused, finished or shut down; it is asked again if the mission continues);
    False when it was answered first. A withdrawn query is not an expired one."""
    with database.transaction() as tx:
        cursor = tx.execute(
            "UPDATE queries SET state = 'withdrawn' "
            "WHERE id = ? AND session_id = ? AND state = 'pending'",
            (query_id, session_id),
        )
        if cursor.rowcount == 0:
            return False
        add_event(
            tx,
            "query_withdrawn",
            {"query_id": query_id},
            study_id=_study_of(tx, session_id),
            session_id=session_id,
        )
        return True


def expire_all_pending(database: Database, session_id: str) -> int:
    """Expire every pending query of a session (its mission is gone); returns how many."""
    pending = database.query(
        "SELECT id FROM queries WHERE session_id = ? AND state = 'pending'", (session_id,)
    )
    return sum(expire_query(database, session_id, row["id"]) for row in pending)


def get_feedback(database: Database, query_id: str) -> dict[str, Any]:
    rows = database.query("SELECT * FROM feedback WHERE query_id = ?", (query_id,))
    if not rows:
        raise NotFound(f"no feedback for query {query_id!r}")
    return rows[0]


def study_training_rows(
    database: Database, study_id: str, condition: str | None = None
) -> list[dict[str, Any]]:
    """Every answered query of a study's non-withdrawn participants, with its place
    ``descriptors`` (the model's inputs; rows stored before descriptors existed are
    left out), its ``scene`` and its session's ``session_state``, oldest first; only
    the sessions of ``condition`` when given. Pilot sessions' answers are never
    training rows."""
    rows = database.query(
        "SELECT q.descriptors, q.scene, s.state AS session_state, f.* FROM feedback f "
        "JOIN queries q ON q.id = f.query_id "
        "JOIN sessions s ON s.id = f.session_id "
        "JOIN participants p ON p.id = s.participant_id "
        "WHERE s.study_id = :study AND p.withdrawn = 0 AND s.pilot = 0 "
        "AND q.descriptors IS NOT NULL "
        "AND (:condition IS NULL OR s.condition = :condition) ORDER BY f.id",
        {"study": study_id, "condition": condition},
    )
    return [{**r, "descriptors": json.loads(r["descriptors"])} for r in rows]


def yoked_schedule(
    database: Database, study_id: str, session_id: str, partner_condition: str = "plba"
) -> tuple[float, ...] | None:
    """When a yoked session asks: the simulated times its partner was asked at.

    The partner is the ``partner_condition`` session (real, not a pilot) of the same
    rank in order of arrival as ``session_id`` among its own condition's sessions; when
    that one has not ended yet, the latest ended one. ``None`` when the study has no
    ended partner session yet.
    """
    rows = database.query(
        "SELECT s.id, s.condition, s.state FROM sessions s WHERE s.study_id = ? "
        "AND s.pilot = 0 ORDER BY s.created_at, s.rowid",
        (study_id,),
    )
    own = next((r for r in rows if r["id"] == session_id), None)
    if own is None:
        return None
    rank = [r["id"] for r in rows if r["condition"] == own["condition"]].index(session_id)
    ended = ("mission_complete", "finished", "aborted")
    partners = [r for r in rows if r["condition"] == partner_condition]
    partner = partners[rank] if rank < len(partners) else None
    if partner is None or partner["state"] not in ended:
        done = [r for r in partners if r["state"] in ended]
        partner = done[-1] if done else None
    if partner is None:
        return None
    asked = database.query(
        "SELECT sim_time_s FROM queries WHERE session_id = ? ORDER BY sim_time_s",
        (partner["id"],),
    )
    return tuple(float(r["sim_time_s"]) for r in asked)


def add_trajectory(
    database: Database, session_id: str, samples: Sequence[dict[str, float | int]]
) -> None:
    """Store down-sampled drone states (``sim_time_s, drone, x_m … vz_mps`` per sample).

    A sample of a (session, simulated time, drone) already stored is ignored: a mission
    continued after a restart flies the stretch since its last saved state again."""
    if not samples:
        return
    with database.transaction() as tx:
        tx.table("trajectories").insert_all(
            [{"session_id": session_id, **s} for s in samples], ignore=True
        )


def add_model_version(
    database: Database,
    *,
    study_id: str,
    kind: Literal["fit", "update", "refit"],
    num_data: int,
    metrics: dict[str, Any],
    params: bytes | None,
    condition: str | None = None,
    population_rows: int | None = None,
) -> int:
    """Store a new model version of a study (numbered on from the study's last);
    returns its row id, what ``decisions.model_version`` and ``queries.model_version``
    name. ``population_rows``: the population answers a checkpoint (``params``) learned."""
    with database.transaction() as tx:
        rows = list(
            tx.query(
                "SELECT COALESCE(MAX(version), 0) AS v FROM model_versions WHERE study_id = ?",
                (study_id,),
            )
        )
        version = int(rows[0]["v"]) + 1
        row_id = (
            tx.table("model_versions")
            .insert(
                {
                    "study_id": study_id,
                    "version": version,
                    "kind": kind,
                    "condition": condition,
                    "num_data": int(num_data),
                    "population_rows": population_rows,
                    "metrics": json.dumps(metrics, sort_keys=True),
                    "params": params,
                    "created_at": utc_now(),
                }
            )
            .last_rowid
        )
        assert row_id is not None
        add_event(
            tx,
            "model_version",
            {"id": row_id, "version": version, "kind": kind},
            study_id=study_id,
        )
        return int(row_id)


def withdrawn_participants(database: Database, study_ids: Sequence[str]) -> int:
    """How many participants of the studies ``study_ids`` have withdrawn."""
    marks = ",".join("?" for _ in study_ids)
    rows = database.query(
        f"SELECT COUNT(*) AS n FROM participants WHERE withdrawn = 1 AND study_id IN ({marks})",
        tuple(study_ids),
    )
    return int(rows[0]["n"])


def add_checkpoint(
    database: Database,
    *,
    study_id: str,
    condition: str,
    kind: Literal["fit", "refit"],
    num_data: int,
    population_rows: int,
    metrics: dict[str, Any],
    params: bytes,
    study_ids: Sequence[str],
    withdrawn: int,
) -> int | None:
    """Store a model version with parameters (as :func:`add_model_version`) unless a
    participant of ``study_ids`` (the study and any it starts its population from)
    withdrew since the model's answers were read, that is unless
    :func:`withdrawn_participants` is still ``withdrawn``: no withdrawn participant's
    answers are kept inside a stored model. Returns the row id, or ``None`` when
    nothing was stored."""
    with database.transaction(immediate=True):
        if withdrawn_participants(database, study_ids) != withdrawn:
            return None
        return add_model_version(
            database,
            study_id=study_id,
            kind=kind,
            num_data=num_data,
            metrics=metrics,
            params=params,
            condition=condition,
            population_rows=population_rows,
        )


def model_checkpoints(database: Database, study_id: str, condition: str) -> list[dict[str, Any]]:
    """The study's model versions of ``condition`` that have parameters, newest first:
    ``id``, ``kind``, ``num_data`` and ``population_rows`` (not the parameters,
    :func:`model_params`)."""
    return database.query(
        "SELECT id, kind, num_data, population_rows FROM model_versions "
        "WHERE study_id = ? AND condition = ? AND params IS NOT NULL ORDER BY version DESC",
        (study_id, condition),
    )


def model_params(database: Database, version_id: int) -> bytes | None:
    """The parameters of model version ``version_id`` (``None``: none, or dropped)."""
    rows = database.query("SELECT params FROM model_versions WHERE id = ?", (version_id,))
    return bytes(rows[0]["params"]) if rows and rows[0]["params"] is not None else None


def latest_model_params(database: Database, study_id: str) -> tuple[int, bytes] | None:
    """The newest stored model of a study that has parameters, as ``(num_data, bytes)``."""
    rows = database.query(
        "SELECT num_data, params FROM model_versions WHERE study_id = ? AND params IS NOT NULL "
        "ORDER BY version DESC LIMIT 1",
        (study_id,),
    )
    return (int(rows[0]["num_data"]), bytes(rows[0]["params"])) if rows else None
