"""One session's mission, run in its own thread (DESIGN §3).

The runner is the mission's :class:`sim.protocols.Guidance`: when the query
policy says so it raises a query (stored in the database, shown in the session's
3D view, open over REST), lets the swarm hover until the query is answered or
expires, and hands the answer to the study's learner.
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any, Literal, Protocol

import numpy as np

from app.services.learner import StudyLearner
from db import Database, records
from db import learning as store
from models import QueryPolicy
from sim.behaviour import Behaviour
from sim.mission import Mission
from sim.protocols import GuidanceQuery
from sim.records import DecisionRecord, MissionConfig, MissionMetrics, SwarmSnapshot

logger = logging.getLogger(__name__)

TRAJECTORY_PERIOD_S = 1.0
"""Simulated seconds between stored trajectory samples."""
FLUSH_PERIOD_S = 5.0
"""Simulated seconds between database writes of progress and trajectories."""
VIEW_PERIOD_WALL_S = 1.0 / 20.0
"""Wall seconds between pose updates pushed to the 3D view (20 Hz)."""


class SessionView(Protocol):
    """What the runner needs of the session's 3D view."""

    def update(self, snapshot: SwarmSnapshot) -> None: ...
    def show_prompt(self, query: PendingQuery) -> None: ...
    def clear_prompt(self) -> None: ...
    def notify(self, title: str, body: str) -> None: ...


@dataclass
class PendingQuery:
    """A raised query waiting for its answer."""

    query_id: str
    query: GuidanceQuery
    deadline_monotonic: float
    asked_monotonic: float
    answered: threading.Event = field(default_factory=threading.Event)
    preferred: Behaviour | None = None


@dataclass(frozen=True)
class RunnerConfig:
    """How a session runs.

    Attributes:
        speed: simulated seconds per wall second.
        query_timeout_s: wall seconds a person has to answer.
        first_query_after_s: simulated seconds the swarm flies before the first query,
            so that a person has seen it move before rating it.
        learn: hand each answer to the study's learner. Off for a pilot session,
            whose answers are stored and flown but must not train the model that
            real participants are served.
    """

    speed: float
    query_timeout_s: float
    first_query_after_s: float = 0.0
    learn: bool = True


def record_answer(
    database: Database,
    session_id: str,
    query_id: str,
    ratings: dict[str, int],
    preferred: Behaviour,
    source: Literal["rest", "viewer"],
    response_time_s: float,
) -> None:
    """Store an answer (feedback row, query answered) in one transaction.

    Raises:
        db.learning.QueryConflict: the query is not pending in this session.
    """
    store.answer_query(
        database,
        session_id=session_id,
        query_id=query_id,
        ratings=ratings,
        preferred=preferred.as_tuple(),
        source=source,
        response_time_s=response_time_s,
    )


def policy_allows(policy: QueryPolicy, query: GuidanceQuery, first_query_after_s: float) -> bool:
    """Whether a session asks at ``query``: not before ``first_query_after_s`` simulated
    seconds (a person should see the swarm move first), then as ``policy`` says on the
    estimate's uncertainty and the segment entry (the first segment's entry counts from
    ``first_query_after_s``)."""
    if query.sim_time_s < first_query_after_s:
        return False
    return policy.should_ask(
        query.estimate.uncertainty,
        query.sim_time_s,
        segment_start_s=max(query.segment_start_s, first_query_after_s),
    )


def _place(query: GuidanceQuery) -> str:
    return query.scene.replace("_", " ")


def new_id(prefix: str) -> str:
    return f"{prefix}_{secrets.token_hex(8)}"


class SessionRunner:
    """Drives one session's :class:`sim.mission.Mission` in a thread."""

    def __init__(
        self,
        *,
        database: Database,
        session_id: str,
        study_id: str,
        mission_config: MissionConfig,
        runner_config: RunnerConfig,
        learner: StudyLearner,
        policy: QueryPolicy,
        view: SessionView | None,
        on_end: Callable[[str, Literal["mission_complete", "aborted"]], None],
    ) -> None:
        self._database = database
        self.session_id = session_id
        self.study_id = study_id
        self._mission_config = mission_config
        self._config = runner_config
        self._learner = learner
        self._policy = policy
        self.view = view
        self._on_end = on_end
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pending: PendingQuery | None = None
        self._pending_lock = threading.Lock()
        self._mission: Mission | None = None
        self._trajectory: list[dict[str, Any]] = []
        self.error: BaseException | None = None
        self._pending_resumed = False
        # A mission started again after a restart numbers its decisions after the stored ones.
        self._decision_offset = store.next_decision_idx(database, session_id)
        self.sim_time_s = 0.0
        self.progress = 0.0
        self.behaviour: Behaviour | None = None
        self.scene: str | None = None

    # --- lifecycle -----------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(
            target=self._run, name=f"mission-{self.session_id}", daemon=True
        )
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def request_stop(self) -> None:
        """Ask the mission to stop without waiting for it."""
        self._stop.set()
        with self._pending_lock:
            pending = self._pending
        if pending is not None:
            pending.answered.set()

    def stop(self, timeout_s: float = 60.0) -> None:
        """Stop the mission and wait until its data is written."""
        self.request_stop()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def _run(self) -> None:
        ended: Literal["mission_complete", "aborted"] = "aborted"
        try:
            with Mission(
                self._mission_config,
                self._learner.for_session(self.session_id),
                self,
                on_decision=self._record_decision,
            ) as mission:
                self._mission = mission
                self._loop(mission)
                if mission.finished:
                    ended = "mission_complete"
                self._record_metrics(mission.metrics())
        except Exception as exc:  # the session ends; the error is logged and kept
            logger.exception("session %s mission failed", self.session_id)
            self.error = exc
        finally:
            self._flush()
            if not self._stop.is_set() or ended == "mission_complete":
                self._on_end(self.session_id, ended)

    def _loop(self, mission: Mission) -> None:
        wall_start = time.monotonic()
        sim_start = mission.sim_time_s
        last_view = 0.0
        next_sample = 0.0
        next_flush = FLUSH_PERIOD_S
        while not self._stop.is_set() and not mission.finished:
            before = mission.sim_time_s
            mission.step()
            if self._pending_resumed:
                # The swarm hovered while a query was open: restart the pacing clock.
                self._pending_resumed = False
                wall_start, sim_start = time.monotonic(), mission.sim_time_s
            self.sim_time_s = mission.sim_time_s
            self.progress = mission.progress
            self.behaviour = mission.behaviour
            now = time.monotonic()
            if self.view is not None and now - last_view >= VIEW_PERIOD_WALL_S:
                snapshot = mission.snapshot()
                self.scene = snapshot.scene
                self.view.update(snapshot)
                last_view = now
            if mission.sim_time_s >= next_sample:
                self._sample(mission.snapshot())
                next_sample = mission.sim_time_s + TRAJECTORY_PERIOD_S
            if mission.sim_time_s >= next_flush:
                self._flush()
                next_flush = mission.sim_time_s + FLUSH_PERIOD_S
            target = wall_start + (mission.sim_time_s - sim_start) / self._config.speed
            delay = target - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif mission.sim_time_s == before:
                break  # a mission that no longer advances has ended

    # --- recording -----------------------------------------------------------------------

    def _sample(self, snapshot: SwarmSnapshot) -> None:
        self.scene = snapshot.scene
        for i, (p, v) in enumerate(zip(snapshot.positions_m, snapshot.velocities_mps, strict=True)):
            self._trajectory.append(
                {
                    "sim_time_s": float(snapshot.sim_time_s),
                    "drone": i,
                    "x_m": float(p[0]),
                    "y_m": float(p[1]),
                    "z_m": float(p[2]),
                    "vx_mps": float(v[0]),
                    "vy_mps": float(v[1]),
                    "vz_mps": float(v[2]),
                }
            )

    def _flush(self) -> None:
        samples, self._trajectory = self._trajectory, []
        store.add_trajectory(self._database, self.session_id, samples)
        records.update_sim_time(self._database, self.session_id, self.sim_time_s)

    def _record_metrics(self, metrics: MissionMetrics) -> None:
        """The mission's objective measures, as an event (None where nothing was observed)."""
        payload = {
            name: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for name, v in asdict(metrics).items()
        }
        records.add_session_event(self._database, self.session_id, "mission_metrics", payload)

    def _record_decision(self, record: DecisionRecord) -> None:
        estimate = record.estimate
        store.add_decision(
            self._database,
            self.session_id,
            {
                "idx": self._decision_offset + record.index,
                "sim_time_s": record.sim_time_s,
                "scene": record.scene,
                "descriptors": record.descriptors.tolist(),
                "features": record.features.tolist(),
                "held": record.held,
                "segment_idx": record.segment_index,
                "pred": estimate.mean.as_tuple(),
                "var": estimate.var_f.tolist(),
                "var_norm_max": float(np.max(estimate.var_norm)),
                "asked": record.asked,
                "adj": record.adjusted.as_tuple(),
                "formation": record.formation,
                "loss": record.loss,
                "region_area_m2": record.region_area_m2,
            },
        )

    # --- Guidance ------------------------------------------------------------------------

    def should_ask(self, query: GuidanceQuery) -> bool:
        return policy_allows(self._policy, query, self._config.first_query_after_s)

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        """Raise the query and wait for its answer (the swarm hovers meanwhile)."""
        self._policy.record_ask(query.sim_time_s)
        query_id = new_id("q")
        now = time.monotonic()
        deadline = datetime.now(UTC) + timedelta(seconds=self._config.query_timeout_s)
        store.open_query(
            self._database,
            query_id=query_id,
            session_id=self.session_id,
            study_id=self.study_id,
            decision_idx=self._decision_offset + query.decision_index,
            sim_time_s=query.sim_time_s,
            scene=query.scene,
            descriptors=query.descriptors.tolist(),
            features=query.features.tolist(),
            current=query.current.as_tuple(),
            predicted=query.estimate.mean.as_tuple(),
            variance=query.estimate.var_f.tolist(),
            deadline_at=deadline.isoformat(timespec="microseconds"),
        )
        pending = PendingQuery(
            query_id=query_id,
            query=query,
            deadline_monotonic=now + self._config.query_timeout_s,
            asked_monotonic=now,
        )
        with self._pending_lock:
            self._pending = pending
            # A stop requested while the query was being opened found no pending
            # query to wake; without this the mission would wait the whole timeout.
            if self._stop.is_set():
                pending.answered.set()
        if self.view is not None:
            self.view.show_prompt(pending)
        pending.answered.wait(self._config.query_timeout_s)
        with self._pending_lock:
            self._pending = None
        self._pending_resumed = True
        if self.view is not None:
            self.view.clear_prompt()
        preferred = pending.preferred
        if preferred is None:
            # Timed out, or the mission is stopping: the query expires unless an
            # answer reached the database first.
            if store.expire_query(self._database, self.session_id, query_id):
                if self.view is not None and not self._stop.is_set():
                    self.view.notify(
                        "No answer in time",
                        f"The swarm flies its safest behaviour while over the {_place(query)}.",
                    )
                return None
            feedback = store.get_feedback(self._database, query_id)
            preferred = Behaviour.from_array(
                [feedback[f"pref_{n}"] for n in records.BEHAVIOUR_COLUMNS]
            )
        try:
            if self._config.learn:
                self._learner.learn(
                    self.session_id, query.descriptors, preferred, scene=query.scene
                )
        except (ValueError, RuntimeError):
            # The answer is stored and flown; a model that cannot learn it must not
            # end the participant's session.
            logger.exception("session %s: the learner rejected an answer", self.session_id)
        if self.view is not None:
            self.view.notify(
                "Flying your choice",
                f"The swarm flies the behaviour you chose while over the {_place(query)}.",
            )
        return preferred

    @property
    def pending_query_id(self) -> str | None:
        pending = self._pending
        return None if pending is None else pending.query_id

    def submit_answer(
        self,
        query_id: str,
        ratings: dict[str, int],
        preferred: Behaviour,
        source: Literal["rest", "viewer"],
    ) -> None:
        """Store an answer and release the waiting mission.

        Raises:
            db.learning.QueryConflict: the query is not pending in this session.
        """
        with self._pending_lock:
            pending = self._pending
            response_time_s = (
                time.monotonic() - pending.asked_monotonic
                if pending is not None and pending.query_id == query_id
                else 0.0
            )
            record_answer(
                self._database,
                self.session_id,
                query_id,
                ratings,
                preferred,
                source,
                response_time_s,
            )
            if pending is not None and pending.query_id == query_id:
                pending.preferred = preferred
                pending.answered.set()
