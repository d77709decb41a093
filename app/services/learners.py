"""Which learner serves a study condition: one per ``(study, condition)`` in the process,
built by the console's learner factory and loaded from the stored answers on first use.
"""

from __future__ import annotations

import threading

from app.services.launch import LearnerFactory, console_learner, study_config
from app.services.learner import MODEL_KINDS, StudyLearner
from app.services.refits import FitExecutor
from db import Database, records


class UnknownCondition(ValueError):
    """A session's condition has no learner (it is none of :data:`MODEL_KINDS`)."""

    def __init__(self, study_id: str, condition: str) -> None:
        super().__init__(
            f"study {study_id!r} has no learner for condition {condition!r}: "
            f"the conditions are {', '.join(MODEL_KINDS)}"
        )
        self.study_id = study_id
        self.condition = condition


class Learners:
    """The process's learners, by study and condition.

    Args:
        database: the console's database.
        make: builds a condition's learner (the model preset).
        fit_executor: where every learner's full refits are fitted
            (:mod:`app.services.refits`: a :class:`~app.services.refits.RayFits` runs
            them as Ray tasks); None: where ``make`` put them (in process by default).
    """

    def __init__(
        self,
        database: Database,
        make: LearnerFactory = console_learner,
        *,
        fit_executor: FitExecutor | None = None,
    ) -> None:
        self._database = database
        self._make = make
        self._fit_executor = fit_executor
        self._lock = threading.Lock()
        self._learners: dict[tuple[str, str], StudyLearner] = {}

    def get(self, study_id: str, condition: str) -> StudyLearner:
        """The learner of the study's condition, loaded at its first use.

        Raises:
            UnknownCondition: ``condition`` names no learner.
            db.NotFound: no such study.
        """
        if condition not in MODEL_KINDS:
            raise UnknownCondition(study_id, condition)
        key = (study_id, condition)
        with self._lock:
            learner = self._learners.get(key)
            if learner is None:
                config = study_config(records.get_study(self._database, study_id))
                learner = self._make(self._database, study_id, condition, config)
                if self._fit_executor is not None:
                    learner.fit_executor = self._fit_executor
                learner.load()
                self._learners[key] = learner
            return learner

    def end_session(self, study_id: str, condition: str, session_id: str) -> None:
        """The session's answers join its condition's population model (if its learner
        is loaded here: otherwise its next load reads them)."""
        with self._lock:
            learner = self._learners.get((study_id, condition))
        if learner is not None:
            learner.end_session(session_id)

    def relearn(self, study_id: str) -> None:
        """Retrain the study's learners from the stored feedback (after a withdrawal)."""
        with self._lock:
            learners = [v for (s, _), v in self._learners.items() if s == study_id]
        for learner in learners:
            learner.load()
