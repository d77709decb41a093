"""Where a session's mission writes: the :class:`SessionSink` protocol and the database
behind it.

The runner (:mod:`app.services.runner`) never touches the database: everything it
stores, and the two things it must ask of the stored rows while it runs (closing a
question an answer may have reached first; handing an answer to the learner), go
through one small protocol whose arguments are plain data (numbers, strings, lists,
bytes), so that the same calls can be made in this process (:class:`DatabaseSink`) or
queued in a session worker's outbox and applied by the console's process, the only
database writer (:mod:`app.services.ray_sessions`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from db import Database, records
from db import live_loop as store
from db import mission_state as saved_missions
from db.failures import failure_payload, record_cause
from sim.behaviour import Behaviour

if TYPE_CHECKING:  # the learner's module loads torch: a session worker never imports it
    from app.services.learner import StudyLearner

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SavedProgress:
    """The mission's whole state after a decision, saved with it (:mod:`db.mission_state`).

    Attributes:
        decisions: decision points the mission has run.
        sim_time_s: simulated time of the state.
        progress: share of the site covered (0 … 1).
        state: the encoded state (``sim.mission_state.MissionState.to_bytes()``).
    """

    decisions: int
    sim_time_s: float
    progress: float
    state: bytes


class SessionSink(Protocol):
    """What a session's mission writes, and the two questions it asks of the stored rows."""

    def decision(
        self,
        decision: dict[str, Any],
        trajectory: list[dict[str, Any]],
        saved: SavedProgress | None,
    ) -> None:
        """Store a decision row (``db.live_loop.add_decision``'s ``decision``) with the
        trajectory flown up to it, the session's simulated time and the mission state
        after it, in one transaction; on an error nothing is stored."""
        ...

    def flush(self, trajectory: list[dict[str, Any]], sim_time_s: float) -> None:
        """The last write: the trajectory since the last decision and how far the
        mission came."""
        ...

    def event(self, kind: str, payload: dict[str, Any]) -> None:
        """A session event (``mission_restored``, ``mission_metrics``)."""
        ...

    def failure(self, kind: str, cause: dict[str, Any]) -> None:
        """A failure of one of :data:`db.failures.FAILURE_KINDS` with its cause
        (:func:`db.failures.failure_payload`, taken where it was raised); never raises."""
        ...

    def open_query(self, query: dict[str, Any]) -> None:
        """Store a raised question as pending (``db.live_loop.open_query``'s fields but
        the session's, the study's and the serving model version)."""
        ...

    def close_query(self, query_id: str, *, withdraw: bool) -> Behaviour | None:
        """Close an unanswered question: withdrawn (the mission stops) or expired (no
        answer in time). Returns None when it was closed, or the preferred behaviour of
        the answer that was stored first (the swarm flies it)."""
        ...

    def learn(
        self, query_id: str, descriptors: list[float], preferred: Behaviour, scene: str
    ) -> None:
        """Hand a stored answer to the session's learner; a learner that fails is
        recorded (``learner_failed``) and never raises."""
        ...


class DatabaseSink:
    """A session's writes straight to the console's database (this process writes them).

    Args:
        database: the console's database.
        session_id: the session.
        study_id: its study.
        learner: its condition's learner: the model version stored with each decision
            and question is the one serving at the moment it is written.
    """

    def __init__(
        self, database: Database, session_id: str, study_id: str, learner: StudyLearner
    ) -> None:
        self._database = database
        self.session_id = session_id
        self.study_id = study_id
        self._learner = learner

    def decision(
        self,
        decision: dict[str, Any],
        trajectory: list[dict[str, Any]],
        saved: SavedProgress | None,
    ) -> None:
        with self._database.transaction():
            store.add_decision(
                self._database, self.session_id, decision, model_version=self._learner.version
            )
            store.add_trajectory(self._database, self.session_id, trajectory)
            records.update_sim_time(self._database, self.session_id, decision["sim_time_s"])
            if saved is not None:
                saved_missions.save(
                    self._database,
                    self.session_id,
                    decisions=saved.decisions,
                    sim_time_s=saved.sim_time_s,
                    progress=saved.progress,
                    state=saved.state,
                )

    def flush(self, trajectory: list[dict[str, Any]], sim_time_s: float) -> None:
        store.add_trajectory(self._database, self.session_id, trajectory)
        records.update_sim_time(self._database, self.session_id, sim_time_s)

    def event(self, kind: str, payload: dict[str, Any]) -> None:
        records.add_session_event(self._database, self.session_id, kind, payload)

    def failure(self, kind: str, cause: dict[str, Any]) -> None:
        record_cause(self._database, self.session_id, kind, cause)

    def open_query(self, query: dict[str, Any]) -> None:
        store.open_query(
            self._database,
            session_id=self.session_id,
            study_id=self.study_id,
            model_version=self._learner.version,
            **query,
        )

    def close_query(self, query_id: str, *, withdraw: bool) -> Behaviour | None:
        close = store.withdraw_query if withdraw else store.expire_query
        if close(self._database, self.session_id, query_id):
            return None
        feedback = store.get_feedback(self._database, query_id)
        return Behaviour.from_array([feedback[f"pref_{n}"] for n in records.BEHAVIOUR_COLUMNS])

    def learn(
        self, query_id: str, descriptors: list[float], preferred: Behaviour, scene: str
    ) -> None:
        try:
            self._learner.learn(
                self.session_id, np.asarray(descriptors, dtype=np.float64), preferred, scene=scene
            )
        except Exception as exc:
            # The answer is stored and flown; a model that cannot learn it (or a store
            # that cannot record the model) must not end the participant's session.
            logger.exception("session %s: the learner failed on an answer", self.session_id)
            self.failure(
                "learner_failed", failure_payload(exc, query_id=query_id, kept_flying=True)
            )
