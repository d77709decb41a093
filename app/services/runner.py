"""One session's mission, run in its own thread (docs/architecture.md §4).

The runner is the mission's :class:`sim.protocols.Guidance`: when the query
policy says so it raises a query (stored in the database, shown in the session's
3D view, open over REST), lets the swarm hover until the query is answered or
expires, and hands the answer to the study's learner.

The runner reads and writes no database row itself: what it stores goes through its
:class:`~app.services.sink.SessionSink` (the database in this process, or a session
worker's outbox that the console's process drains, :mod:`app.services.ray_sessions`),
and what it needs of the stored rows to continue a mission (:class:`History`) is read
for it before it starts. Each decision point is stored in one transaction with the
trajectory flown up to it, the session's simulated time and the whole mission state
(:mod:`sim.mission_state`, :mod:`db.mission_state`). A runner started for a session
that has a saved state (after a crash, a restart of the console or a pause)
continues the mission from it: the same simulated time, swarm, route, behaviour
and held answer; the query policy counts the questions already raised; decisions
keep numbering after the stored ones. A question raised by a decision that the
crash kept from being stored is not asked again: its answer (or its expiry) is
flown when the continued mission reaches that decision.

Failures are recorded as session events with their cause (:mod:`db.failures`): a
mission that raises ends aborted; a learner that cannot learn a stored answer is
recorded and the swarm flies the answer anyway; a last write that fails ends the
session aborted rather than leaving it running.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, Literal

from app.core.ids import new_id
from app.services.recorder import SessionRecorder
from app.services.sink import SessionSink
from app.services.types import MissionEnd, MissionStopping, PendingQuery, SessionView, ViewFrame
from db import Database, NotFound, records
from db import live_loop as store
from db import mission_state as saved_missions
from db.failures import failure_payload
from db.mission_state import SavedMission
from models.query import QueryPolicy
from sim.behaviour import Behaviour
from sim.decision import formation_label
from sim.mission import Mission
from sim.mission_state import MissionState
from sim.protocols import GuidanceQuery, PreferenceSource
from sim.records import DecisionRecord, MissionConfig

logger = logging.getLogger(__name__)

TRAJECTORY_PERIOD_S = 1.0
"""Simulated seconds between stored trajectory samples (one at the first control step at
or after each multiple, so a continued mission samples the same times)."""
VIEW_PERIOD_WALL_S = 1.0 / 20.0
"""Wall seconds between pose updates drawn in the 3D view (20 Hz)."""
BURST_WALL_S = 0.25
"""How far (wall seconds) a mission runs ahead of the clock before it sleeps."""
LOGGED_DRAW_FAILURES = 5
"""Failed draws in the 3D view logged one by one per mission (then only counted)."""


@dataclass(frozen=True)
class RunnerConfig:
    """How a session runs.

    Attributes:
        speed: simulated seconds per wall second.
        query_timeout_s: wall seconds a person has to answer.
        first_query_after_s: simulated seconds the swarm flies before the first query,
            so that a person has seen it move before rating it; counted from the moment
            the participant's 3D view has shown the scene when ``wait_for_view``.
        wait_for_view: raise no question before :meth:`SessionRunner.view_shown` (the
            participant's page says its 3D view shows the scene): on a console with 3D
            views. Without one the question panel is all there is, and the practice
            question came before the session.
        answer_hold_min_s: the study's minimum time an answer is flown (for the notice;
            the mission holds it, :class:`sim.records.MissionConfig`).
        learn: hand each answer to the study's learner. Off for a pilot session,
            whose answers are stored and flown but must not train the model that
            real participants are served.
    """

    speed: float
    query_timeout_s: float
    first_query_after_s: float = 0.0
    learn: bool = True
    wait_for_view: bool = False
    answer_hold_min_s: float = 0.0


@dataclass(frozen=True)
class SessionPlan:
    """What a session's mission and view are built from, as plain data (it crosses to a
    session worker).

    Attributes:
        session_id: the session.
        study_id: its study.
        title: the label of its 3D view (the study's name).
        mission: its mission's configuration.
        runner: how it runs.
        policy: its query policy's settings (:func:`app.services.launch.policy_settings`).
    """

    session_id: str
    study_id: str
    title: str
    mission: MissionConfig
    runner: RunnerConfig
    policy: dict[str, Any]


def response_time_s(asked_at: str, answered_at: datetime) -> float:
    """The participant's response time to a question, in seconds of wall time.

    From the moment the question was shown to the participant (the query's ``asked_at``,
    stored as it opens: the prompt appears in the 3D view and over REST at that moment)
    to the moment the answer arrived (``answered_at``, when the console received it),
    whichever way it came (REST or the 3D view) and whether or not the mission that
    asked still runs. Never negative (a wall clock set back counts as 0).

    Args:
        asked_at: the query's ``asked_at``, ISO 8601 with its UTC offset.
        answered_at: when the answer arrived (timezone-aware).

    Raises:
        ValueError: ``asked_at`` is not an ISO 8601 time with an offset, or
            ``answered_at`` has none.
    """
    try:
        asked = datetime.fromisoformat(asked_at)
    except ValueError as exc:
        raise ValueError(f"asked_at ({asked_at!r}) is not an ISO 8601 time") from exc
    if asked.tzinfo is None or answered_at.tzinfo is None:
        raise ValueError(f"asked_at ({asked_at!r}) and answered_at must carry a UTC offset")
    return max(0.0, (answered_at - asked).total_seconds())


def record_answer(
    database: Database,
    session_id: str,
    query_id: str,
    ratings: dict[str, int],
    preferred: Behaviour,
    source: Literal["rest", "viewer"],
) -> None:
    """Store an answer arriving now (feedback row with its :func:`response_time_s`, query
    answered) in one transaction: what the answer route calls (``source`` ``viewer``
    only appears on rows from before the question moved to the page's panel).

    Raises:
        db.live_loop.QueryConflict: the query is not pending in this session.
    """
    arrived = datetime.now(UTC)
    try:
        asked_at = str(store.get_query(database, query_id)["asked_at"])
    except NotFound as exc:
        raise store.QueryConflict(f"query {query_id!r} is not a query of this session") from exc
    store.answer_query(
        database,
        session_id=session_id,
        query_id=query_id,
        ratings=ratings,
        preferred=preferred.as_tuple(),
        source=source,
        response_time_s=response_time_s(asked_at, arrived),
    )


@dataclass(frozen=True)
class History:
    """What a mission started again needs of the session's stored rows (read just before
    it starts, after the questions its old mission left open were expired).

    Attributes:
        stored_decisions: decision rows stored (the next decision's ``idx``).
        questions_asked: questions the session has raised (the query policy's count).
        last_ask_s: simulated time of the latest (None: none yet).
        replay: queries raised by decisions that were not stored (a crash, a stop while
            asking), by decision idx, with their answer's ``pref_*`` columns.
    """

    stored_decisions: int
    questions_asked: int
    last_ask_s: float | None
    replay: dict[int, dict[str, Any]]


def read_history(database: Database, session_id: str) -> History:
    """The session's :class:`History` as stored now."""
    stored = store.next_decision_idx(database, session_id)
    asked, last_ask_s = saved_missions.questions_asked(database, session_id)
    replay = {
        int(q["decision_idx"]): q for q in saved_missions.queries_from(database, session_id, stored)
    }
    return History(stored, asked, last_ask_s, replay)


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


def _place(scene: str) -> str:
    return scene.replace("_", " ")


def _flown(record: DecisionRecord) -> str:
    """What the swarm flies, in words: formation, spacing, height."""
    b = record.adjusted
    return f"{formation_label(record.formation)}, {b.inner_m:.0f} m apart, {b.height_m:.0f} m up"


def flying_notice(record: DecisionRecord, *, answer_scene: str, hold_min_s: float) -> str:
    """What an answered question makes the swarm fly (docs/method.md §4, held answers):
    the answer for the rest of its scene segment and at least ``hold_min_s``, then the
    model's prediction again; when safety overrides the answer's formation (or height),
    which formation is flown instead and why."""
    hold = f"while over the {_place(answer_scene)} (at least {hold_min_s:.0f} s)"
    then = "after that, the swarm flies what the model predicts you prefer."
    if record.override is None:
        return f"Flying your choice {hold}: {_flown(record)}; {then}"
    if record.formation != record.wanted_formation:
        return (
            f"Flying {formation_label(record.formation)} instead of your "
            f"{formation_label(record.wanted_formation)}: {record.override}. The rest of "
            f"your choice is kept {hold}; {then}"
        )
    return f"Flying your choice {hold}, except: {record.override}; {then}"


def expired_notice(record: DecisionRecord) -> str:
    """What an unanswered question leaves the swarm flying: the model's prediction for
    this participant (not a slowest, safest behaviour), while over that scene."""
    override = "" if record.override is None else f" ({record.override})"
    return (
        "No answer in time: the swarm flies what the model predicts you prefer while over "
        f"the {_place(record.scene)}, now {formation_label(record.formation)}{override}."
    )


def override_notice(record: DecisionRecord) -> str:
    """What the swarm flies instead of the model's prediction, and why (safety)."""
    if record.formation != record.wanted_formation:
        return (
            f"Flying {formation_label(record.formation)} instead of the predicted "
            f"{formation_label(record.wanted_formation)}: {record.override}."
        )
    return f"Flying what the model predicts you prefer, except: {record.override}."


class SessionRunner:
    """Drives one session's :class:`sim.mission.Mission` in a thread.

    Args:
        sink: where the mission's rows go.
        preference: the session's learner, as its mission sees it.
        saved: the state a mission started again continues from (None: a new mission).
        history: reads the session's :class:`History` when the mission starts.
        view: the session's 3D view, or None.
        on_end: what the runner calls when its mission ends by itself.
    """

    def __init__(
        self,
        *,
        sink: SessionSink,
        session_id: str,
        mission_config: MissionConfig,
        runner_config: RunnerConfig,
        preference: PreferenceSource,
        policy: QueryPolicy,
        saved: SavedMission | None,
        history: Callable[[], History],
        view: SessionView | None,
        on_end: MissionEnd,
    ) -> None:
        self._sink = sink
        self.session_id = session_id
        self._mission_config = mission_config
        self._config = runner_config
        self._preference = preference
        self._policy = policy
        self._history = history
        self.view = view
        self._on_end = on_end
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pending: PendingQuery | None = None
        self._pending_lock = threading.Lock()
        self._mission: Mission | None = None
        self._recorder = SessionRecorder(sink)
        self.error: BaseException | None = None
        self._pending_resumed = False
        self._saved = saved
        # Stored decision idx minus the mission's own decision index (set at start:
        # a mission that cannot continue from a saved state numbers after the stored).
        self._decision_offset = 0
        # Queries raised by decisions that were not stored (a crash, a stop while asking),
        # by decision idx: the answer is flown, an unanswered one asked again.
        self._replay: dict[int, dict[str, Any]] = {}
        self._abandoned_decision = False
        self.sim_time_s = 0.0 if self._saved is None else self._saved.sim_time_s
        self.progress = 0.0 if self._saved is None else self._saved.progress
        self.behaviour: Behaviour | None = None
        self.scene: str | None = None
        self.notice: str | None = None
        """What the participant is told the swarm flies because of the last question
        (the answer while it is held, or the prediction after it expired while over that
        scene), from the decision that flies it; else None."""
        self._notice_title: str | None = None
        self._answer_scene = ""
        self._expired_segment: int | None = None
        self._shown_at_s: float | None = None
        self.awaiting_view = runner_config.wait_for_view
        """No question is raised until the participant's page says its view shows the
        scene (:meth:`view_shown`)."""
        self._draw_failures = 0
        self._frames: list[ViewFrame] = []

    # --- lifecycle -----------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(
            target=self._run, name=f"mission-{self.session_id}", daemon=True
        )
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def ready(self, timeout_s: float) -> bool:
        """A thread runs from :meth:`start` on, its view built before it: ready at once."""
        return self._thread is not None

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
        failed = False
        try:
            with self._open_mission() as mission:
                self._mission = mission
                self._loop(mission)
                if mission.finished:
                    ended = "mission_complete"
                self._recorder.metrics(mission.metrics())
        except MissionStopping:
            pass  # stopped while waiting for a prediction: continued from the saved state
        except Exception as exc:  # the session ends; the cause is recorded
            logger.exception("session %s mission failed", self.session_id)
            self.error, failed = exc, True
            self._failure("mission_failed", exc, sim_time_s=self.sim_time_s)
        finally:
            try:
                self._recorder.flush(self.sim_time_s)
            except Exception as exc:  # the data since the last decision is lost
                logger.exception("session %s: the last write failed", self.session_id)
                self.error, failed = self.error or exc, True
                self._failure(
                    "flush_failed",
                    exc,
                    sim_time_s=self.sim_time_s,
                    samples_lost=self._recorder.unsaved_samples,
                )
            if failed:
                ended = "aborted"
            # A stopped mission that neither failed nor completed stays running, to
            # continue from its saved state when it is started again.
            if failed or not self._stop.is_set() or ended == "mission_complete":
                self._end(ended)

    def _end(self, ended: Literal["mission_complete", "aborted"]) -> None:
        try:
            self._on_end(self.session_id, ended)
        except Exception as exc:
            logger.exception("session %s: ending it failed", self.session_id)
            self._failure("mission_failed", exc, ending_as=ended)

    def _failure(self, kind: str, exc: BaseException, **context: Any) -> None:
        try:
            self._sink.failure(kind, failure_payload(exc, **context))
        except Exception:  # a caller handling a failure never gets a second exception
            logger.exception("session %s: could not record a %s failure", self.session_id, kind)

    def _open_mission(self) -> Mission:
        """The session's mission: continued from its saved state when it has one (with
        the configuration it started with, whatever the study's is now; a state that
        cannot be restored is recorded and the mission starts at t = 0), with the query
        policy's count and the decision numbering carried on."""
        saved, state = self._saved, None
        if saved is not None:
            try:
                state = MissionState.from_bytes(saved.state)
            except ValueError as exc:
                self._state_unusable(exc, saved.sim_time_s)
        mission = self._new_mission(self._mission_config if state is None else state.config)
        if state is not None:
            try:
                mission.restore(state)
            except ValueError as exc:
                mission.close()
                self._state_unusable(exc, state.time_s)
                mission, state = self._new_mission(self._mission_config), None
        try:
            history = self._history()
            stored, asked = history.stored_decisions, history.questions_asked
            self._decision_offset = stored - mission.decisions
            self._policy.restore(asked, history.last_ask_s)
            self._replay = dict(history.replay)
            self.sim_time_s, self.progress = mission.sim_time_s, mission.progress
            if state is not None:
                self._sink.event(
                    "mission_restored",
                    {"sim_time_s": mission.sim_time_s, "decisions": stored, "questions": asked},
                )
        except BaseException:
            mission.close()
            raise
        return mission

    def _state_unusable(self, exc: ValueError, sim_time_s: float) -> None:
        logger.warning("session %s: saved mission state unusable: %s", self.session_id, exc)
        self._failure("mission_state_unusable", exc, sim_time_s=sim_time_s)

    def _new_mission(self, config: MissionConfig) -> Mission:
        return Mission(
            config,
            self._preference,
            self,
            on_decision=self._record_decision,
        )

    def _loop(self, mission: Mission) -> None:
        """Fly ``mission`` at the study's speed, in bursts.

        The loop steps until the mission is :data:`BURST_WALL_S` ahead of the wall
        clock, then sleeps until the clock has caught up with it. A paced step after a
        50 ms sleep costs about twice the CPU of the same step run back to back (the
        caches have gone cold), so stepping in bursts is what lets one core fly many
        sessions. The 3D view does not see the bursts: each pose is handed to it with
        the wall time it belongs to (:data:`app.services.types.ViewFrame`) and drawn
        then, at :data:`VIEW_PERIOD_WALL_S`; what the console reports (simulated time,
        progress) runs up to one burst ahead of the view.
        """
        wall_start = time.monotonic()
        sim_start = mission.sim_time_s
        last_frame = -math.inf
        # Samples at the first step at or after each multiple of the period; a continued
        # mission has sampled every multiple up to its state's time already.
        period = TRAJECTORY_PERIOD_S
        next_k = 0 if mission.sim_time_s == 0.0 else math.floor(sim_start / period + 1e-9) + 1
        while not self._stop.is_set() and not mission.finished:
            before = mission.sim_time_s
            mission.step()
            if self._pending_resumed:
                # The swarm hovered while a query was open: restart the pacing clock.
                self._pending_resumed = False
                wall_start, sim_start = time.monotonic(), mission.sim_time_s
                last_frame = -math.inf
            self.sim_time_s = mission.sim_time_s
            self.behaviour = mission.behaviour
            due = wall_start + (mission.sim_time_s - sim_start) / self._config.speed
            if self.view is not None and due - last_frame >= VIEW_PERIOD_WALL_S - 1e-9:
                snapshot = mission.snapshot()
                self._set_scene(snapshot.scene)
                self._frames.append((due, snapshot))
                last_frame = due
            if mission.sim_time_s >= next_k * period - 1e-9:
                snapshot = mission.snapshot()
                self._set_scene(snapshot.scene)
                self._recorder.sample(snapshot)
                self.progress = mission.progress
                next_k = math.floor(mission.sim_time_s / period + 1e-9) + 1
            ahead = due - time.monotonic()
            if ahead >= BURST_WALL_S:
                self.progress = mission.progress
                self._show_frames()
                self._stop.wait(ahead)
            elif ahead <= 0.0:
                self._show_frames()  # behind the clock: draw as it goes
                if mission.sim_time_s == before:
                    break  # a mission that no longer advances has ended
        self.progress = mission.progress
        self._show_frames()

    def _show_frames(self) -> None:
        """Hand the poses taken since the last call to the 3D view."""
        if self._frames:
            frames, self._frames = self._frames, []
            self._draw("update", frames)

    def _draw(self, what: str, *args: Any) -> None:
        """Draw in the 3D view, if there is one. The view is the participant's window on
        the mission, not part of it: a draw that fails (viser 1.1.1 sets an asyncio
        event from this thread, which races its event loop now and then: "deque mutated
        during iteration") is logged and the mission flies on; the next draw, 50 ms
        later, shows the swarm again."""
        if self.view is None:
            return
        try:
            getattr(self.view, what)(*args)
        except Exception:
            self._draw_failures += 1
            if self._draw_failures <= LOGGED_DRAW_FAILURES:
                logger.warning(
                    "session %s: drawing %s in the 3D view failed",
                    self.session_id,
                    what,
                    exc_info=True,
                )

    def _set_scene(self, scene: str) -> None:
        self.scene = scene  # the segment's scene (the snapshot's), as the panel's query

    def _tell(self, record: DecisionRecord) -> None:
        """Tell the participant what the swarm flies because of the last question, from
        the decision that flies it (the page's status bar reads :attr:`notice`; the 3D
        view shows it too when it changes)."""
        if record.asked:
            self._expired_segment = record.segment_index if record.expired else None
            self._answer_scene = record.scene
        elif record.segment_index != self._expired_segment:
            self._expired_segment = None
        title: str | None = None
        draw = True
        if record.held:
            title = "Flying your choice" if record.override is None else "Flying another formation"
            text = flying_notice(
                record, answer_scene=self._answer_scene, hold_min_s=self._config.answer_hold_min_s
            )
        elif self._expired_segment is not None:
            title, text = "No answer in time", expired_notice(record)
        elif record.override is not None:
            # the prediction made safe: said on the page, not popped up in the view at
            # every decision where it starts or stops
            title, text, draw = "Kept safe", override_notice(record), False
        self.scene = record.scene
        if title is None:
            self.notice = self._notice_title = None
            return
        changed = (title, text) != (self._notice_title, self.notice)
        self.notice, self._notice_title = text, title
        if changed and draw:
            self._draw("notify", title, text)

    # --- recording -----------------------------------------------------------------------

    def _record_decision(self, record: DecisionRecord) -> None:
        if self._abandoned_decision:
            return  # stopped while asking; the saved state stays before this decision
        mission = self._mission
        self._tell(record)
        self._recorder.decision(
            record,
            idx=self._decision_offset + record.index,
            state=None if mission is None else mission.export_state(),
            progress=self.progress if mission is None else mission.progress,
        )

    # --- Guidance ------------------------------------------------------------------------

    def view_shown(self) -> None:
        """The participant's page says its 3D view shows the scene: questions may come,
        the first ``first_query_after_s`` simulated seconds from now."""
        if self._shown_at_s is None:
            self._shown_at_s = self.sim_time_s
            self.awaiting_view = False

    def should_ask(self, query: GuidanceQuery) -> bool:
        if self._decision_offset + query.decision_index in self._replay:
            return True
        first_after_s = self._config.first_query_after_s
        if self._config.wait_for_view:
            shown_at_s = self._shown_at_s
            if shown_at_s is None:
                return False
            first_after_s += shown_at_s
        return policy_allows(self._policy, query, first_after_s)

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        """Raise the query and wait for its answer (the swarm hovers meanwhile)."""
        # The decision asking may have started a new segment: the status names its scene
        # while the swarm hovers, as the panel does (no snapshot is taken meanwhile).
        self.scene = query.scene
        replay = self._replay.pop(self._decision_offset + query.decision_index, None)
        if replay is None:
            self._policy.record_ask(query.sim_time_s)
        elif (answer := self._replayed_answer(replay, query)) is not None:
            return answer
        # else: the question this decision raised before the mission stopped was never
        # answered: it is asked again (the policy counted it once already)
        query_id = new_id("q")
        deadline = datetime.now(UTC) + timedelta(seconds=self._config.query_timeout_s)
        self._sink.open_query(
            {
                "query_id": query_id,
                "decision_idx": self._decision_offset + query.decision_index,
                "sim_time_s": query.sim_time_s,
                "scene": query.scene,
                "descriptors": query.descriptors.tolist(),
                "features": query.features.tolist(),
                "current": query.current.as_tuple(),
                "predicted": query.estimate.mean.as_tuple(),
                "variance": query.estimate.var_f.tolist(),
                "deadline_at": deadline.isoformat(timespec="microseconds"),
            }
        )
        pending = PendingQuery(query_id=query_id, query=query)
        self._show_frames()  # the swarm hovers from here: the view catches up first
        with self._pending_lock:
            self._pending = pending
            # A stop requested while the query was being opened found no pending
            # query to wake; without this the mission would wait the whole timeout.
            if self._stop.is_set():
                pending.answered.set()
        self._draw("show_prompt", pending)
        pending.answered.wait(self._config.query_timeout_s)
        with self._pending_lock:
            self._pending = None
        self._pending_resumed = True
        self._draw("clear_prompt")
        preferred = pending.preferred
        if preferred is None:
            # Timed out, or the mission is stopping: the query expires unless an
            # answer reached the database first.
            # The mission stops (paused, finished, shut down) before a person could
            # answer: the question is withdrawn, not expired; this decision is not
            # stored, and the continued mission asks its question again.
            stopping = self._stop.is_set()
            preferred = self._sink.close_query(query_id, withdraw=stopping)
            if preferred is None:
                if stopping:
                    self._abandoned_decision = True
                return None
        if self._config.learn:
            self._sink.learn(query_id, query.descriptors.tolist(), preferred, query.scene)
        return preferred

    def _replayed_answer(self, stored: dict[str, Any], query: GuidanceQuery) -> Behaviour | None:
        """The answer to a query this decision raised before the mission stopped (its
        decision was not stored): the stored answer, learned already (the learner loads
        the session's answers), or ``None`` when it was not answered (an open one is
        expired now)."""
        if stored["state"] == "pending":
            answer = self._sink.close_query(str(stored["id"]), withdraw=False)
        elif stored["state"] == "answered":
            answer = Behaviour.from_array([stored[f"pref_{n}"] for n in records.BEHAVIOUR_COLUMNS])
        else:
            answer = None
        return answer

    @property
    def pending_query_id(self) -> str | None:
        pending = self._pending
        return None if pending is None else pending.query_id

    def submit_answer(self, query_id: str, preferred: Behaviour) -> None:
        """Release the mission waiting for ``query_id`` with its answer, stored already
        (:func:`record_answer`); an answer to another question is ignored (the mission
        reads a stored answer when it closes its question)."""
        with self._pending_lock:
            pending = self._pending
            if pending is not None and pending.query_id == query_id:
                pending.preferred = preferred
                pending.answered.set()
