"""A running session's saved mission state, and what its mission needs to continue.

A session's mission saves its state (an opaque blob, ``sim.mission_state``) at every
decision point, in the transaction that stores the decision itself, so the saved
state and the stored decisions always agree: ``decisions`` is the number of stored
decision rows. The query policy's state is the session's ``queries`` rows
(:func:`questions_asked`), so it needs no copy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from db.database import Database, utc_now


@dataclass(frozen=True)
class SavedMission:
    """A session's saved mission state.

    Attributes:
        decisions: decision points the mission had run (the next decision's ``idx``).
        sim_time_s: simulated time of the state.
        progress: share of the site covered then (0 … 1).
        state: the encoded state (``sim.mission_state.MissionState.to_bytes()``).
        saved_at: when it was saved (ISO 8601, UTC).
    """

    decisions: int
    sim_time_s: float
    progress: float
    state: bytes
    saved_at: str


def save(
    database: Database,
    session_id: str,
    *,
    decisions: int,
    sim_time_s: float,
    progress: float,
    state: bytes,
) -> None:
    """Replace the session's saved mission state (one row per session).

    Call it inside the transaction that stores the decision it follows.

    Raises:
        ValueError: ``decisions`` or ``sim_time_s`` is negative.
    """
    if decisions < 0:
        raise ValueError(f"decisions must be >= 0, got {decisions!r}")
    if not sim_time_s >= 0.0:
        raise ValueError(f"sim_time_s must be >= 0, got {sim_time_s!r}")
    with database.transaction() as tx:
        tx.execute(
            "INSERT INTO mission_states (session_id, decisions, sim_time_s, progress, state, "
            "saved_at) VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (session_id) DO UPDATE SET "
            "decisions = excluded.decisions, sim_time_s = excluded.sim_time_s, "
            "progress = excluded.progress, state = excluded.state, saved_at = excluded.saved_at",
            (session_id, int(decisions), float(sim_time_s), float(progress), state, utc_now()),
        )


def load(database: Database, session_id: str) -> SavedMission | None:
    """The session's saved mission state, or ``None`` when it has none."""
    rows = database.query(
        "SELECT decisions, sim_time_s, progress, state, saved_at FROM mission_states "
        "WHERE session_id = ?",
        (session_id,),
    )
    if not rows:
        return None
    r = rows[0]
    return SavedMission(
        decisions=int(r["decisions"]),
        sim_time_s=float(r["sim_time_s"]),
        progress=float(r["progress"]),
        state=bytes(r["state"]),
        saved_at=str(r["saved_at"]),
    )


def questions_asked(database: Database, session_id: str) -> tuple[int, float | None]:
    """How many questions the session has raised (answered, expired or pending; a
    question asked again after a stop counts once, by its decision) and the simulated
    time of the latest: the query policy's state (``models.QueryPolicy.restore``)."""
    rows = database.query(
        "SELECT COUNT(DISTINCT decision_idx) AS n, MAX(sim_time_s) AS last FROM queries "
        "WHERE session_id = ?",
        (session_id,),
    )
    last = rows[0]["last"]
    return int(rows[0]["n"]), None if last is None else float(last)


def queries_from(database: Database, session_id: str, decision_idx: int) -> list[dict[str, Any]]:
    """The session's queries raised at decision ``decision_idx`` or later, oldest first,
    with their answer's ``pref_*`` columns (``NULL`` unless answered): raised by a
    decision whose row (and state) a crash kept from being stored."""
    return database.query(
        "SELECT q.id, q.decision_idx, q.state, q.sim_time_s, q.scene, "
        "f.pref_inner, f.pref_height, f.pref_speed, f.pref_safety, f.pref_formation "
        "FROM queries q LEFT JOIN feedback f ON f.query_id = q.id "
        "WHERE q.session_id = ? AND q.decision_idx >= ? ORDER BY q.decision_idx, q.asked_at",
        (session_id, int(decision_idx)),
    )
