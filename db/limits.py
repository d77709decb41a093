"""Sessions that ended badly: a completion code for a participant whose mission failed."""

from __future__ import annotations

from db.database import Database
from db.records import add_event, get_session

FINISHED_AFTER_FAILURE = "session_finished_after_failure"
"""The event recording that an aborted session's participant took their code."""


def code_after_failure(database: Database, session_id: str, completion_code: str) -> str:
    """Give an aborted session ``completion_code`` unless it already has a code; the
    session stays ``aborted`` (for the experimenter) and an event records the code.

    The check and the write are one write transaction, so of simultaneous calls only
    the first stores its code and every caller gets that one.

    Returns:
        The session's completion code.

    Raises:
        db.NotFound: no such session.
        ValueError: the session is not aborted.
    """
    with database.transaction(immediate=True) as tx:
        row = get_session(database, session_id)
        if row["completion_code"]:
            return str(row["completion_code"])
        if row["state"] != "aborted":
            raise ValueError(f"session {session_id!r} is {row['state']}, not aborted")
        tx.table("sessions").update(session_id, {"completion_code": completion_code})
        add_event(
            tx,
            FINISHED_AFTER_FAILURE,
            {"completion_code": completion_code},
            study_id=row["study_id"],
            session_id=session_id,
        )
    return completion_code
