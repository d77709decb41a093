"""Reading and writing the study records: studies, participants, sessions, events.

Every function takes the :class:`~db.database.Database` (or an open transaction
handle) explicitly; nothing here holds state.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import sqlite_utils

from db.database import Database, utc_now

BEHAVIOUR_COLUMNS = ("inner", "height", "speed", "safety", "formation")
"""Suffixes of the per-behaviour columns (``pred_inner``, ``pref_height`` …), fixed by the
migrations: the behaviour names of ``sim.behaviour`` in its order, which
``tests/app/test_vocabulary.py`` checks against the vocabulary and the tables."""


class NotFound(LookupError):
    """The requested row does not exist."""


def add_event(
    tx: sqlite_utils.Database,
    kind: str,
    payload: dict[str, Any] | None = None,
    *,
    study_id: str | None = None,
    session_id: str | None = None,
) -> None:
    """Append an audit-trail event inside an open transaction."""
    tx.table("events").insert(
        {
            "at": utc_now(),
            "study_id": study_id,
            "session_id": session_id,
            "kind": kind,
            "payload": json.dumps(payload or {}, sort_keys=True),
        }
    )


def behaviour_columns(prefix: str, values: list[float] | tuple[float, ...]) -> dict[str, float]:
    """``{prefix_inner: v0, prefix_height: v1, …}`` from five behaviour values."""
    if len(values) != len(BEHAVIOUR_COLUMNS):
        raise ValueError(f"values must have {len(BEHAVIOUR_COLUMNS)} entries, got {len(values)}")
    return {f"{prefix}_{n}": float(v) for n, v in zip(BEHAVIOUR_COLUMNS, values, strict=True)}


def behaviour_values(row: dict[str, Any], prefix: str) -> list[float]:
    """The five behaviour values stored under ``prefix`` in ``row``."""
    return [float(row[f"{prefix}_{n}"]) for n in BEHAVIOUR_COLUMNS]


# --- studies -------------------------------------------------------------------------------


def create_study(database: Database, study_id: str, name: str, config: dict[str, Any]) -> None:
    with database.transaction() as tx:
        tx.table("studies").insert(
            {
                "id": study_id,
                "name": name,
                "config": json.dumps(config, sort_keys=True),
                "created_at": utc_now(),
            }
        )
        add_event(tx, "study_created", {"name": name}, study_id=study_id)


def _study_row(row: dict[str, Any]) -> dict[str, Any]:
    return {**row, "config": json.loads(row["config"])}


def get_study(database: Database, study_id: str) -> dict[str, Any]:
    rows = database.query("SELECT * FROM studies WHERE id = ?", (study_id,))
    if not rows:
        raise NotFound(f"study {study_id!r} not found")
    return _study_row(rows[0])


def study_exists(database: Database, study_id: str) -> bool:
    return bool(database.query("SELECT 1 FROM studies WHERE id = ?", (study_id,)))


def list_studies(database: Database) -> list[dict[str, Any]]:
    return [_study_row(r) for r in database.query("SELECT * FROM studies ORDER BY created_at")]


def find_study_by_name(database: Database, name: str) -> dict[str, Any] | None:
    rows = database.query("SELECT * FROM studies WHERE name = ? ORDER BY created_at", (name,))
    return _study_row(rows[0]) if rows else None


# --- participants and sessions ------------------------------------------------------------


def create_session(
    database: Database,
    *,
    session_id: str,
    participant_id: str,
    study_id: str,
    participant_label: str | None,
    condition: str,
    seed: int,
    token_hash: str,
    pilot: bool = False,
    demo: bool = False,
) -> None:
    """Create a participant (unless it exists) and a session for it, atomically.

    ``pilot`` marks a session of the experimenter's scripted participants: it is
    stored and exported like any other, but trains no model and counts in no
    condition assignment. ``demo`` marks the demo study's session that
    ``python -m app`` creates for the participant link it prints (nobody consented to
    it): the export leaves it out unless asked for it (:func:`db.export.export_study`).
    """
    now = utc_now()
    with database.transaction() as tx:
        if not list(tx.query("SELECT id FROM participants WHERE id = ?", (participant_id,))):
            tx.table("participants").insert(
                {
                    "id": participant_id,
                    "study_id": study_id,
                    "label": participant_label,
                    "consent_at": None,
                    "declined_at": None,
                    "withdrawn": 0,
                    "created_at": now,
                }
            )
        tx.table("sessions").insert(
            {
                "id": session_id,
                "study_id": study_id,
                "participant_id": participant_id,
                "condition": condition,
                "seed": seed,
                "token_hash": token_hash,
                "pilot": int(bool(pilot)),
                "demo": int(bool(demo)),
                "state": "created",
                "sim_time_s": 0.0,
                "completion_code": None,
                "created_at": now,
                "started_at": None,
                "finished_at": None,
            }
        )
        add_event(
            tx,
            "session_created",
            {
                "participant_id": participant_id,
                "condition": condition,
                "seed": seed,
                "pilot": bool(pilot),
                "demo": bool(demo),
            },
            study_id=study_id,
            session_id=session_id,
        )


def create_session_in_turn(
    database: Database,
    *,
    session_id: str,
    participant_id: str,
    study_id: str,
    participant_label: str | None,
    conditions: Sequence[str],
    seed: int,
    token_hash: str,
    pilot: bool = False,
    demo: bool = False,
) -> str:
    """Create a session like :func:`create_session` with the next condition in turn.

    The condition is ``conditions[n % len(conditions)]``, where ``n`` counts the
    study's assignments of the same kind (pilot or real, see :func:`count_assignments`):
    its sessions and its withdrawn participants' tombstones, so that a withdrawal does
    not hand the next arrival a condition the turn already gave.
    Counting and inserting are one write transaction, begun before the count, so
    sessions created at the same moment, by threads of this process or by other
    processes on the same file, each take a turn of their own.

    Returns:
        The condition assigned.

    Raises:
        NotFound: no such study (nothing is written).
        ValueError: ``conditions`` is empty.
    """
    if not conditions:
        raise ValueError("conditions must not be empty")
    with database.transaction(immediate=True):
        # These reads run inside the transaction, and create_session's own transaction
        # is a savepoint of it: the count and the insert commit together.
        get_study(database, study_id)
        existing = count_assignments(database, study_id, pilot=pilot)
        condition = conditions[existing % len(conditions)]
        create_session(
            database,
            session_id=session_id,
            participant_id=participant_id,
            study_id=study_id,
            participant_label=participant_label,
            condition=condition,
            seed=seed,
            token_hash=token_hash,
            pilot=pilot,
            demo=demo,
        )
    return condition


def get_session(database: Database, session_id: str) -> dict[str, Any]:
    rows = database.query("SELECT * FROM sessions WHERE id = ?", (session_id,))
    if not rows:
        raise NotFound(f"session {session_id!r} not found")
    return rows[0]


def find_session_by_token_hash(database: Database, token_hash: str) -> dict[str, Any] | None:
    rows = database.query("SELECT * FROM sessions WHERE token_hash = ?", (token_hash,))
    return rows[0] if rows else None


def count_sessions(database: Database, study_id: str, *, pilot: bool) -> int:
    """How many sessions of the study there are, pilot ones or real ones."""
    rows = database.query(
        "SELECT COUNT(*) AS n FROM sessions WHERE study_id = ? AND pilot = ?",
        (study_id, int(pilot)),
    )
    return int(rows[0]["n"])


def count_assignments(database: Database, study_id: str, *, pilot: bool) -> int:
    """How many conditions the study's turn has assigned, pilot or real: its sessions
    plus the tombstones of withdrawn participants' sessions
    (:func:`db.participation.withdraw_participant`)."""
    rows = database.query(
        "SELECT (SELECT COUNT(*) FROM sessions WHERE study_id = :study AND pilot = :pilot) "
        "+ (SELECT COUNT(*) FROM assignment_tombstones WHERE study_id = :study "
        "AND pilot = :pilot) AS n",
        {"study": study_id, "pilot": int(pilot)},
    )
    return int(rows[0]["n"])


def set_session_state(
    database: Database,
    session_id: str,
    state: str,
    *,
    sim_time_s: float | None = None,
    completion_code: str | None = None,
) -> None:
    """Move a session to ``state`` and record the transition as an event."""
    now = utc_now()
    changes: dict[str, Any] = {"state": state}
    if state == "running":
        changes["started_at"] = now
    if state in ("finished", "aborted"):
        changes["finished_at"] = now
    if sim_time_s is not None:
        changes["sim_time_s"] = float(sim_time_s)
    if completion_code is not None:
        changes["completion_code"] = completion_code
    with database.transaction() as tx:
        row = list(tx.query("SELECT study_id FROM sessions WHERE id = ?", (session_id,)))
        if not row:
            raise NotFound(f"session {session_id!r} not found")
        tx.table("sessions").update(session_id, changes)
        add_event(
            tx,
            f"session_{state}",
            {k: v for k, v in changes.items() if k != "state"},
            study_id=row[0]["study_id"],
            session_id=session_id,
        )


def finish_session(
    database: Database, session_id: str, completion_code: str, *, sim_time_s: float | None
) -> str:
    """Mark the session finished with ``completion_code``, unless it already is.

    The check and the write are one write transaction, so of simultaneous finishes
    only the first writes its code; every caller gets the code that was stored.

    Returns:
        The session's completion code.

    Raises:
        NotFound: no such session.
    """
    with database.transaction(immediate=True):
        row = get_session(database, session_id)
        if row["state"] == "finished" and row["completion_code"]:
            return str(row["completion_code"])
        set_session_state(
            database,
            session_id,
            "finished",
            sim_time_s=sim_time_s,
            completion_code=completion_code,
        )
        return completion_code


def add_study_event(
    database: Database, study_id: str, kind: str, payload: dict[str, Any] | None = None
) -> None:
    """Record an event about a study as a whole (e.g. a rejected model refit)."""
    with database.transaction() as tx:
        add_event(tx, kind, payload, study_id=study_id)


def add_session_event(
    database: Database, session_id: str, kind: str, payload: dict[str, Any] | None = None
) -> None:
    """Record an event about one session (e.g. the participant's page lost focus)."""
    with database.transaction() as tx:
        row = list(tx.query("SELECT study_id FROM sessions WHERE id = ?", (session_id,)))
        if not row:
            raise NotFound(f"session {session_id!r} not found")
        add_event(tx, kind, payload, study_id=row[0]["study_id"], session_id=session_id)


def update_sim_time(database: Database, session_id: str, sim_time_s: float) -> None:
    """Record how far a running session's mission has come (no event: it is progress)."""
    with database.transaction() as tx:
        tx.table("sessions").update(session_id, {"sim_time_s": float(sim_time_s)})
