"""A session's records: creation, consent, its link's token and its completion code.

What is written here is one transaction each (:mod:`db.records`,
:mod:`db.participation`); the missions themselves are :mod:`app.services.live`'s.
"""

from __future__ import annotations

import secrets
from typing import Any

from app.core.ids import new_id
from app.core.security import hash_token, new_token
from app.services.launch import study_config
from db import Database, participation, records
from db import limits as failures

_CODE_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"


def completion_code() -> str:
    return "".join(secrets.choice(_CODE_ALPHABET) for _ in range(10))


class Sessions:
    """Creates sessions and ends them on record.

    Args:
        database: the console's database.
    """

    def __init__(self, database: Database) -> None:
        self._database = database

    def create(
        self,
        study_id: str,
        participant_label: str | None,
        *,
        pilot: bool = False,
        demo: bool = False,
    ) -> tuple[str, str]:
        """Create a session of ``study_id``; returns ``(session_id, token)``.

        A ``pilot`` session (a scripted participant of the experimenter's) is served
        by its condition's model like any other but never trains it, and it is left
        out of the real participants' turn: pilots take the conditions in a turn of
        their own. A ``demo`` session (the demo study's, for the participant link
        ``python -m app`` prints) is left out of the export unless asked for.

        Raises:
            db.NotFound: no such study.
        """
        config = study_config(records.get_study(self._database, study_id))
        session_id = new_id("s")
        token = new_token()
        # Counterbalanced assignment: conditions in turn, in order of arrival; the
        # turn is counted and taken in one write transaction, so two participants
        # arriving at the same moment never share it.
        records.create_session_in_turn(
            self._database,
            session_id=session_id,
            participant_id=new_id("p"),
            study_id=study_id,
            participant_label=participant_label,
            conditions=config.conditions,
            seed=config.site_seed,
            token_hash=hash_token(token),
            pilot=pilot,
            demo=demo,
        )
        return session_id, token

    def join_with_consent(
        self, study_id: str, participant_label: str | None
    ) -> tuple[str, str, bool]:
        """A consenting visitor's session of ``study_id``: the one their label already
        has (never a pilot's), or a new one with the next condition in turn and their
        consent recorded, in one write transaction
        (:func:`db.participation.join_with_consent`).

        Returns:
            ``(session_id, token, created)``; a resumed session's link is renewed to
            ``token``.

        Raises:
            db.NotFound: no such study (nothing is written).
        """
        config = study_config(records.get_study(self._database, study_id))
        token = new_token()
        row, created = participation.join_with_consent(
            self._database,
            study_id=study_id,
            label=participant_label,
            session_id=new_id("s"),
            participant_id=new_id("p"),
            conditions=config.conditions,
            seed=config.site_seed,
            token_hash=hash_token(token),
        )
        return str(row["id"]), token, created

    def for_token(self, token: str) -> dict[str, Any] | None:
        """The session a participant's token opens, or None."""
        return records.find_session_by_token_hash(self._database, hash_token(token))

    def complete(self, session_id: str, *, sim_time_s: float | None) -> str:
        """Store the session's completion code (its mission has been stopped) and
        return it. A session whose mission failed (``aborted``) gets a code too and
        stays ``aborted`` for the experimenter (:func:`db.limits.code_after_failure`);
        of simultaneous calls only the first stores its code, and all get that one."""
        if records.get_session(self._database, session_id)["state"] == "aborted":
            return failures.code_after_failure(self._database, session_id, completion_code())
        return records.finish_session(
            self._database, session_id, completion_code(), sim_time_s=sim_time_s
        )
