"""The session manager: the one object the routes talk to.

A thin facade over the three services of a session, each answering one question:

- :class:`~app.services.sessions.Sessions`: which sessions exist (creation, consent,
  tokens, completion codes);
- :class:`~app.services.live.LiveRuns`: which missions run here (start, answers,
  the cap, idle pauses, release, shutdown);
- :class:`~app.services.learners.Learners`: which learner serves a condition.

One manager lives in the process (one uvicorn worker).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from app.core.config import Settings
from app.services.launch import CONSOLE, Services
from app.services.learners import Learners
from app.services.live import LiveRuns
from app.services.refits import FitExecutor
from app.services.sessions import Sessions
from db import Database, records
from db import live_loop as store
from sim.behaviour import Behaviour


@dataclass(frozen=True)
class SessionStatus:
    """A session as the API reports it."""

    row: dict[str, Any]
    sim_time_s: float
    progress: float
    scene: str | None
    behaviour: Behaviour | None
    pending_query_id: str | None
    answered: int
    expired: int
    mission_running: bool
    notice: str | None
    """What the swarm flies because of the last question (its answer, or the prediction
    after it expired) while that lasts; None otherwise."""
    awaiting_view: bool = False
    """The mission raises no question until the page says its 3D view shows the scene."""


class SessionManager:
    """The process's sessions, their missions and their learners.

    Args:
        database: the console's database.
        settings: the console's settings.
        services: what learners, missions and views are built with.
        with_viewer: False is ``services`` without its 3D view.
        fit_executor: where the learners' full fits run (:mod:`app.services.refits`;
            None: in this process).
        clock: monotonic seconds, for the participants' absence (injected in tests).
    """

    def __init__(
        self,
        database: Database,
        settings: Settings,
        *,
        services: Services = CONSOLE,
        with_viewer: bool = True,
        clock: Callable[[], float] = time.monotonic,
        fit_executor: FitExecutor | None = None,
    ):
        if not with_viewer:
            services = replace(services, viewer=None)
        self._database = database
        self.sessions = Sessions(database)
        self.learners = Learners(database, services.learner, fit_executor=fit_executor)
        self.live = LiveRuns(database, settings, self.learners, services=services, clock=clock)
        # What the routes ask of the live runs and the learners, under the same names.
        self.start = self.live.start
        self.seen = self.live.seen
        self.check_room = self.live.check_room
        self.check_room_for = self.live.check_room_for
        self.viewer_client = self.live.viewer_client
        self.has_view = self.live.has_view
        self.viewer_port = self.live.viewer_port
        self.viewer_address = self.live.viewer_address
        self.answer = self.live.answer
        self.view_shown = self.live.view_shown
        self.preview = self.live.preview
        self.page_left = self.live.page_left
        self.page_back = self.live.page_back
        self.reap_idle = self.live.reap_idle
        self.shutdown = self.live.shutdown
        self.stop = self.live.stop
        """Stop a session's mission and view for good, without changing its state
        (withdrawal)."""
        self.relearn = self.learners.relearn
        """Retrain the study's learners from the stored feedback (after a withdrawal)."""

    @property
    def running_count(self) -> int:
        """Missions running now (pilot ones included)."""
        return self.live.running_count

    # --- sessions ------------------------------------------------------------------------

    def create_session(
        self,
        study_id: str,
        participant_label: str | None,
        speed: float | None,
        *,
        pilot: bool = False,
    ) -> tuple[str, str]:
        """Create a session (:meth:`Sessions.create`) whose mission runs at ``speed``
        (None: the study's).

        Raises:
            db.NotFound: no such study.
        """
        session_id, token = self.sessions.create(study_id, participant_label, pilot=pilot)
        if speed is not None:
            self.live.set_speed(session_id, speed)
        return session_id, token

    def join_with_consent(
        self, study_id: str, participant_label: str | None
    ) -> tuple[str, str, bool]:
        """:meth:`Sessions.join_with_consent` while there is room for a session.

        Raises:
            db.NotFound: no such study (nothing is written).
            StudyFull: as many sessions run as the console allows (nothing is written).
        """
        records.get_study(self._database, study_id)
        self.live.check_room()
        return self.sessions.join_with_consent(study_id, participant_label)

    def session_for_token(self, token: str) -> dict[str, Any] | None:
        return self.sessions.for_token(token)

    def status(self, session_id: str) -> SessionStatus:
        """The session's state and where its mission is; reads only (a status never
        starts a mission: :meth:`LiveRuns.start` does).

        Raises:
            db.NotFound: no such session.
        """
        row = records.get_session(self._database, session_id)
        live = self.live.figures(session_id)
        counts = store.query_counts(self._database, session_id)
        pending = store.pending_query(self._database, session_id)
        return SessionStatus(
            row=row,
            sim_time_s=live.sim_time_s if live is not None else float(row["sim_time_s"]),
            progress=live.progress if live is not None else 0.0,
            scene=live.scene if live is not None else None,
            behaviour=live.behaviour if live is not None else None,
            pending_query_id=None if pending is None else pending["id"],
            answered=counts.answered,
            expired=counts.expired,
            mission_running=self.live.running_here(session_id),
            notice=getattr(live, "notice", None),
            awaiting_view=bool(getattr(live, "awaiting_view", False)),
        )

    # --- ending --------------------------------------------------------------------------

    def finish(self, session_id: str) -> str:
        """Stop the mission, save its data, and return the completion code.

        A session whose mission failed (``aborted``) gets a code too and stays
        ``aborted`` for the experimenter (:func:`db.limits.code_after_failure`).
        """
        row = records.get_session(self._database, session_id)
        if row["completion_code"]:
            return str(row["completion_code"])
        with self.live.ending(session_id) as figures:
            code = self.sessions.complete(
                session_id, sim_time_s=None if figures is None else figures.sim_time_s
            )
        if records.get_session(self._database, session_id)["state"] != "aborted":
            self.learners.end_session(row["study_id"], row["condition"], session_id)
        return code
