"""A participant's way through a study: joining, consent, page events, withdrawal.

Every function takes the :class:`~db.database.Database`; each is one transaction.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from db.database import Database, utc_now
from db.records import NotFound, add_event, create_session_in_turn, get_session

SESSION_TABLES = (
    "feedback_out_of_range",
    "feedback",
    "queries",
    "decisions",
    "trajectories",
    "events",
    "mission_states",
)
"""Tables whose rows belong to one session, deleted when its participant withdraws
(children first, so that foreign keys hold at every step)."""


@dataclass(frozen=True)
class ParticipantSession:
    """One session of a participant."""

    session_id: str
    study_id: str


def participant_sessions(database: Database, participant_id: str) -> list[ParticipantSession]:
    """The participant's sessions (none for an unknown participant), oldest first."""
    rows = database.query(
        "SELECT id, study_id FROM sessions WHERE participant_id = ? ORDER BY created_at, id",
        (participant_id,),
    )
    return [ParticipantSession(str(r["id"]), str(r["study_id"])) for r in rows]


def find_session_by_label(database: Database, study_id: str, label: str) -> dict[str, Any] | None:
    """The newest session of the study's non-withdrawn participant called ``label``.

    Pilot sessions are never found: a visitor whose label happens to be a pilot
    bot's (``bot-0`` …) gets a session of their own, not the bot's.
    """
    rows = database.query(
        "SELECT s.* FROM sessions s JOIN participants p ON p.id = s.participant_id "
        "WHERE s.study_id = ? AND p.label = ? AND p.withdrawn = 0 AND s.pilot = 0 "
        "ORDER BY s.created_at DESC LIMIT 1",
        (study_id, label),
    )
    return rows[0] if rows else None


def replace_token_hash(database: Database, session_id: str, token_hash: str) -> None:
    """Give a session a new link (the old one stops working), as an event."""
    with database.transaction() as tx:
        rows = list(tx.query("SELECT study_id FROM sessions WHERE id = ?", (session_id,)))
        if not rows:
            raise NotFound(f"session {session_id!r} not found")
        tx.execute("UPDATE sessions SET token_hash = ? WHERE id = ?", (token_hash, session_id))
        add_event(
            tx, "session_link_renewed", {}, study_id=rows[0]["study_id"], session_id=session_id
        )


class LabelTaken(RuntimeError):
    """The label already has a session of the study: a label alone does not open it.

    Attributes:
        session_id: that session (for the audit event; never shown to the caller).
    """

    def __init__(self, session_id: str) -> None:
        super().__init__("this label already has a session of the study")
        self.session_id = session_id


def join_with_consent(
    database: Database,
    *,
    study_id: str,
    label: str | None,
    session_id: str,
    participant_id: str,
    conditions: Sequence[str],
    seed: int,
    token_hash: str,
) -> tuple[dict[str, Any], bool]:
    """A consenting visitor's new session, unless their label already has one.

    A session ``session_id`` is created with the next condition in turn
    (:func:`~db.records.create_session_in_turn`) and its participant's consent
    recorded. The lookup, the creation and the consent are one write transaction
    (``BEGIN IMMEDIATE``): all of it is written or none, and of joins of one label at
    the same moment exactly one creates the session. A label is no password: a
    ``label`` that already has a session (:func:`find_session_by_label`; never a
    pilot's) gets it neither handed over nor its link renewed (only the study cookie
    or the link itself opens it).

    Returns:
        The session's row, and True (it was created now).

    Raises:
        LabelTaken: the label already has a session (nothing is written).
        NotFound: no such study (nothing is written).
    """
    with database.transaction(immediate=True):
        # Everything below runs inside this transaction; the helpers' own
        # transactions are savepoints of it.
        if label is not None:
            existing = find_session_by_label(database, study_id, label)
            if existing is not None:
                raise LabelTaken(str(existing["id"]))
        create_session_in_turn(
            database,
            session_id=session_id,
            participant_id=participant_id,
            study_id=study_id,
            participant_label=label,
            conditions=conditions,
            seed=seed,
            token_hash=token_hash,
        )
        record_consent(database, session_id)
        return get_session(database, session_id), True


def record_consent(database: Database, session_id: str) -> None:
    """Mark the session's participant as having consented (now)."""
    with database.transaction() as tx:
        rows = list(
            tx.query("SELECT study_id, participant_id FROM sessions WHERE id = ?", (session_id,))
        )
        if not rows:
            raise NotFound(f"session {session_id!r} not found")
        tx.execute(
            "UPDATE participants SET consent_at = COALESCE(consent_at, ?) WHERE id = ?",
            (utc_now(), rows[0]["participant_id"]),
        )
        add_event(
            tx,
            "consent_given",
            {"participant_id": rows[0]["participant_id"]},
            study_id=rows[0]["study_id"],
            session_id=session_id,
        )


def record_decline(
    database: Database, study_id: str, participant_id: str, label: str | None
) -> None:
    """Store a declined consent: a participant row with its decline time, nothing else."""
    now = utc_now()
    with database.transaction() as tx:
        if not list(tx.query("SELECT id FROM studies WHERE id = ?", (study_id,))):
            raise NotFound(f"study {study_id!r} not found")
        tx.table("participants").insert(
            {
                "id": participant_id,
                "study_id": study_id,
                "label": label,
                "consent_at": None,
                "declined_at": now,
                "withdrawn": 0,
                "created_at": now,
            }
        )
        add_event(tx, "consent_declined", {"participant_id": participant_id}, study_id=study_id)


def has_session_event(database: Database, session_id: str, kind: str) -> bool:
    rows = database.query(
        "SELECT 1 FROM events WHERE session_id = ? AND kind = ? LIMIT 1", (session_id, kind)
    )
    return bool(rows)


def withdraw_participant(database: Database, participant_id: str) -> dict[str, int]:
    """Delete every row of a participant's sessions, keep an audit event.

    The participant row stays as a withdrawn stub (no label) so the withdrawal is
    on record; the event names the participant and how many rows went. Each deleted
    session leaves a tombstone of its assignment (``assignment_tombstones``: study,
    condition, pilot flag, when assigned and withdrawn; nothing about the participant),
    which the condition turn keeps counting (:func:`~db.records.count_assignments`).

    Returns:
        Rows deleted per table.

    Raises:
        NotFound: no such participant.
    """
    with database.transaction() as tx:
        found = list(tx.query("SELECT study_id FROM participants WHERE id = ?", (participant_id,)))
        if not found:
            raise NotFound(f"participant {participant_id!r} not found")
        study_id = found[0]["study_id"]
        rows = list(
            tx.query(
                "SELECT id, study_id, condition, pilot, created_at FROM sessions "
                "WHERE participant_id = ?",
                (participant_id,),
            )
        )
        sessions = [r["id"] for r in rows]
        now = utc_now()
        # The condition turn keeps counting the withdrawn assignments (not their data).
        tx.table("assignment_tombstones").insert_all(
            {
                "study_id": r["study_id"],
                "condition": r["condition"],
                "pilot": r["pilot"],
                "assigned_at": r["created_at"],
                "withdrawn_at": now,
            }
            for r in rows
        )
        deleted: dict[str, int] = {}
        marks = ",".join("?" for _ in sessions)
        for table in SESSION_TABLES:
            if not sessions:
                deleted[table] = 0
                continue
            cursor = tx.execute(f"DELETE FROM {table} WHERE session_id IN ({marks})", sessions)
            deleted[table] = int(cursor.rowcount)
        cursor = tx.execute("DELETE FROM sessions WHERE participant_id = ?", (participant_id,))
        deleted["sessions"] = int(cursor.rowcount)
        if deleted.get("feedback", 0):
            # Saved models were trained on the withdrawn answers: drop their parameters
            # (the versions' metrics stay); the learners retrain without them.
            cursor = tx.execute(
                "UPDATE model_versions SET params = NULL WHERE study_id = ? AND params IS NOT NULL",
                (study_id,),
            )
            deleted["model_params"] = int(cursor.rowcount)
        tx.execute(
            "UPDATE participants SET withdrawn = 1, label = NULL WHERE id = ?", (participant_id,)
        )
        tx.table("events").insert(
            {
                "at": now,
                "study_id": study_id,
                "session_id": None,
                "kind": "participant_withdrawn",
                "payload": json.dumps(
                    {"participant_id": participant_id, "deleted": deleted}, sort_keys=True
                ),
            }
        )
        return deleted
