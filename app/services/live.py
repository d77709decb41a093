"""The missions running in this process: start, answers, pause, release and shutdown.

One :class:`LiveRuns` lives in the process (one uvicorn worker). It owns each running
session's mission (:class:`~app.services.types.LiveMission`) and 3D view, built by the
console's :class:`~app.services.launch.Services`.

Limits: at most ``PLBA_MAX_RUNNING_SESSIONS`` missions run at once; a participant's
session that would pass the cap is refused with :class:`StudyFull` (counted and
started under one lock, so simultaneous arrivals never pass it). Pilot sessions count
towards the cap but are never refused: the experimenter starts them on purpose, a
bounded number at a time.

Starting is explicit: :meth:`LiveRuns.start` (``POST /api/sessions/{id}/start``) is the
only way a mission starts, or a paused session or one stopped by a restart resumes.
Everything else only reads: a participant's poll marks them present
(:meth:`LiveRuns.seen`, in memory) and :meth:`LiveRuns.check_room_for` tells a page
whether its session could start now, but neither starts a runner or a view or writes a
row. A session whose participant has been away (no poll, no view client) for
``PLBA_IDLE_PAUSE_S`` is paused by a background reaper: its mission thread and viser
server are released, its state stays ``running``, and it resumes when the participant's
page calls start again (events ``session_paused`` / ``session_resumed``). A closed tab
pauses within seconds: the page says it went away (``page_closed`` or ``page_hidden``,
:meth:`LiveRuns.page_left`) and, once its 3D view's websocket has closed too and no poll
came back for :data:`PAGE_GONE_PAUSE_S`, the session is paused the same way. A question
open at the pause is withdrawn (not expired: nobody failed to answer it in time) and
asked again when the mission resumes (docs/method.md §4). A mission that ends, however
it ends, releases its thread and viser server at once. Shutting down (SIGTERM or Ctrl-C)
pauses every running session the same way (``session_paused`` ``{"why": "shutdown"}``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

from app.core.config import Settings
from app.services.launch import Services, build_session, warm_site
from app.services.learners import Learners
from app.services.presence import Periodic, Presence
from app.services.runner import record_answer
from app.services.types import LiveMission, LiveView, MissionEnded
from db import Database, records
from db import live_loop as store
from sim.behaviour import Behaviour

logger = logging.getLogger(__name__)

ACTIVE_STATES = ("created", "running")
RETRY_WHEN_FULL_S = 30
"""Seconds a participant turned away by a full study is told to wait (``Retry-After``)."""
STOP_WAIT_S = 60.0
"""Longest wait for a stopping mission to write its data."""
READY_WAIT_S = 60.0
"""Longest wait, after a start, for the mission to run and its view to listen (a session
worker on Ray starts a process and builds its view first)."""
PAUSED = "session_paused"
RESUMED = "session_resumed"
PAGE_GONE_PAUSE_S = 3.0
"""Wall seconds after its page went away (closed or hidden, its 3D view disconnected
and no poll since) before a session is paused: a reload comes back well within it."""


class StudyFull(RuntimeError):
    """As many sessions run as the console allows (``PLBA_MAX_RUNNING_SESSIONS``).

    Attributes:
        running: sessions running now.
        limit: the cap.
        retry_after_s: seconds after which to try again.
    """

    def __init__(self, running: int, limit: int) -> None:
        super().__init__(f"the study is full: {running} of {limit} sessions are running")
        self.running = running
        self.limit = limit
        self.retry_after_s = RETRY_WHEN_FULL_S


ENDED_BECAUSE = {
    "mission_complete": "its mission reached its end",
    "finished": "its participant finished it",
    "aborted": "its mission failed",
}
"""Why a session in each ended state cannot start again (the 409's sentence)."""


class SessionEnded(RuntimeError):
    """The session's mission cannot start: the session has ended, or is being finished
    or withdrawn.

    Attributes:
        session_id: the session.
        state: its state (``mission_complete``, ``finished``, ``aborted``), or
            ``ending`` while it is being finished or withdrawn.
    """

    def __init__(self, session_id: str, state: str) -> None:
        if state in ENDED_BECAUSE:
            why = f"has ended ({state}: {ENDED_BECAUSE[state]})"
        else:
            why = "is being finished or withdrawn"
        super().__init__(f"session {session_id!r} {why}: its mission cannot start again")
        self.session_id = session_id
        self.state = state


@dataclass(frozen=True)
class Figures:
    """Where a released mission had got to."""

    sim_time_s: float
    progress: float
    scene: str | None
    behaviour: Behaviour | None


class LiveRuns:
    """The process's running missions and their views.

    Args:
        database: the console's database.
        settings: the console's settings (the cap, the idle pause, viser's host).
        learners: the learners that serve the missions.
        services: what missions and views are built with.
        clock: monotonic seconds, for the participants' absence (injected in tests).
    """

    def __init__(
        self,
        database: Database,
        settings: Settings,
        learners: Learners,
        *,
        services: Services,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._database = database
        self._settings = settings
        self._learners = learners
        self._services = services
        self._lock = threading.RLock()
        self._runners: dict[str, LiveMission] = {}
        self._viewers: dict[str, LiveView] = {}
        self._speeds: dict[str, float] = {}
        # Missions being stopped (paused, finished, withdrawn), set once their data is
        # written: a session is started again only after its old mission has ended.
        self._stopping: dict[str, threading.Event] = {}
        self._ending: set[str] = set()  # finishing or withdrawn: never started again
        self._paused: set[str] = set()
        self._figures: dict[str, Figures] = {}
        self._presence = Presence(clock)
        self._reaper: Periodic | None = None
        self._closed = False

    # --- what runs -----------------------------------------------------------------------

    @property
    def has_view(self) -> bool:
        """Whether a running session has a 3D view (``PLBA_VIEWER``)."""
        return self._services.viewer is not None

    def runner(self, session_id: str) -> LiveMission | None:
        """The session's mission while it is held here (alive or not yet released)."""
        return self._runners.get(session_id)

    def viewer(self, session_id: str) -> LiveView | None:
        return self._viewers.get(session_id)

    def viewer_address(self, session_id: str) -> tuple[str, int] | None:
        """``(host, port)`` of the session's viser server (None: no view listens now)."""
        view = self._viewers.get(session_id)
        return None if view is None else view.address

    def viewer_port(self, session_id: str) -> int | None:
        address = self.viewer_address(session_id)
        return None if address is None else address[1]

    def figures(self, session_id: str) -> LiveMission | Figures | None:
        """Where the session's mission is (running) or had got to (released here)."""
        runner = self._runners.get(session_id)
        return runner if runner is not None else self._figures.get(session_id)

    @property
    def running_count(self) -> int:
        """Missions running now (pilot ones included)."""
        with self._lock:
            return self._running_locked()

    def set_speed(self, session_id: str, speed: float) -> None:
        """Run the session's mission at ``speed`` simulated seconds per wall second."""
        with self._lock:
            self._speeds[session_id] = speed

    # --- starting ------------------------------------------------------------------------

    def start(self, session_id: str) -> None:
        """Start the session's mission and view, or resume a paused one or one stopped
        by a restart; a mission that runs here is left as it is (calling again is
        harmless). The only way a mission starts.

        Raises:
            db.NotFound: no such session.
            SessionEnded: the session has ended, or is being finished or withdrawn.
            StudyFull: a participant's session would pass ``PLBA_MAX_RUNNING_SESSIONS``
                (nothing is started or written).
        """
        row = records.get_session(self._database, session_id)
        if row["state"] in ACTIVE_STATES and not self.running_here(session_id):
            # The study's site is built once, outside the lock (sessions share it).
            warm_site(self._database, row)
        while True:
            with self._lock:
                row = records.get_session(self._database, session_id)
                if row["state"] not in ACTIVE_STATES:
                    raise SessionEnded(session_id, str(row["state"]))
                if session_id in self._ending:
                    raise SessionEnded(session_id, "ending")
                if self._closed:
                    return  # shutting down: nothing starts any more
                runner = self._runners.get(session_id)
                if runner is not None and runner.alive:
                    self._presence.back(session_id)
                    return
                stopping = self._stopping.get(session_id)
                if stopping is None:
                    if not row["pilot"]:
                        self._check_room_locked()
                    if runner is not None:  # its thread died without ending the session
                        self._runners.pop(session_id)
                    started = self._start_locked(row)
                    self._start_reaper_locked()
                    break
            # Its old mission is still writing its data (it is being paused): wait.
            if not stopping.wait(STOP_WAIT_S):
                return
        # Outside the lock: a session worker on Ray takes a moment to build its view.
        if not started.ready(READY_WAIT_S):
            logger.warning("session %s: its mission was not ready in time", session_id)

    def running_here(self, session_id: str) -> bool:
        """Whether the session's mission runs in this process now."""
        runner = self._runners.get(session_id)
        return runner is not None and runner.alive

    def seen(self, session_id: str) -> None:
        """The participant's page polled: while their mission runs it is not idle.
        Memory only: nothing starts and nothing is written."""
        if session_id in self._runners:
            self._presence.seen(session_id)

    def check_room(self) -> None:
        """Raise :class:`StudyFull` when a participant's new session could not start now."""
        with self._lock:
            self._check_room_locked()

    def check_room_for(self, row: dict[str, Any]) -> None:
        """Raise :class:`StudyFull` when the session ``row`` (a participant's, active, not
        running here) would be refused by :meth:`start` now; reads only.

        A page uses it to show "the study is full" at once; :meth:`start` decides."""
        if row["pilot"] or row["state"] not in ACTIVE_STATES:
            return
        session_id = str(row["id"])
        with self._lock:
            # Running here, or being paused (its place is still its own): it has room.
            if not self.running_here(session_id) and session_id not in self._stopping:
                self._check_room_locked()

    def _running_locked(self) -> int:
        return sum(1 for r in self._runners.values() if r.alive) + len(self._stopping)

    def _check_room_locked(self) -> None:
        running = self._running_locked()
        if running >= self._settings.max_running_sessions:
            raise StudyFull(running, self._settings.max_running_sessions)

    def _start_reaper_locked(self) -> None:
        if self._reaper is None:
            period_s = min(30.0, max(0.05, self._settings.idle_pause_s / 10.0))
            self._reaper = Periodic(period_s, self.reap_idle, "session-reaper")
            self._reaper.start()

    @contextmanager
    def viewer_client(self, session_id: str) -> Iterator[None]:
        """The participant's 3D view is connected for the ``with`` block: the session
        is not idle meanwhile. A view that disconnects after its page said it left
        lets the session pause :data:`PAGE_GONE_PAUSE_S` later."""
        try:
            with self._presence.connected(session_id):
                yield
        finally:
            self._check_gone_later()

    def page_left(self, session_id: str) -> None:
        """The participant's page said it went away (tab closed or hidden): once its 3D
        view has no client and no poll came back for :data:`PAGE_GONE_PAUSE_S`, the
        session pauses (a background check; :meth:`reap_idle` does it)."""
        if session_id in self._runners:
            self._presence.left(session_id)
            self._check_gone_later()

    def page_back(self, session_id: str) -> None:
        """The participant's page is visible again: it is not gone."""
        if session_id in self._runners:
            self._presence.back(session_id)

    def _check_gone_later(self) -> None:
        with self._lock:
            if self._closed:
                return
        timer = threading.Timer(PAGE_GONE_PAUSE_S + 0.1, self._reap_quietly)
        timer.daemon = True
        timer.start()

    def _reap_quietly(self) -> None:
        try:
            self.reap_idle()
        except Exception:
            logger.exception("pausing sessions whose page went away failed")

    def _start_locked(self, row: dict[str, Any]) -> LiveMission:
        session_id = row["id"]
        learner = self._learners.get(row["study_id"], row["condition"])
        old_view = self._viewers.pop(session_id, None)
        if old_view is not None:  # of a mission that died: never left serving
            old_view.close()
        runner, view = build_session(
            self._database,
            row,
            services=self._services,
            learner=learner,
            speed=self._speeds.get(session_id),
            viser_host=self._settings.viser_host,
            on_end=self._on_mission_end,
        )
        if view is not None:
            self._viewers[session_id] = view
        self._runners[session_id] = runner
        self._presence.seen(session_id)
        if row["state"] == "running":
            # Paused, or the process restarted under a running session: its open query
            # died with the old mission.
            store.expire_all_pending(self._database, session_id)
            after = "pause" if session_id in self._paused else "restart"
            self._paused.discard(session_id)
            records.add_session_event(self._database, session_id, RESUMED, {"after": after})
        else:
            records.set_session_state(self._database, session_id, "running")
        runner.start()
        return runner

    def _on_mission_end(self, session_id: str, state: MissionEnded) -> None:
        try:
            row = records.get_session(self._database, session_id)
            if row["state"] == "running":
                records.set_session_state(self._database, session_id, state)
            self._learners.end_session(row["study_id"], row["condition"], session_id)
        finally:
            # Called on the mission's own thread as it ends: nothing to wait for.
            with self._lock:
                runner = self._runners.pop(session_id, None)
                view = self._viewers.pop(session_id, None)
            if runner is not None:
                self._remember(runner)
            if view is not None:
                view.close()

    def _remember(self, runner: LiveMission) -> None:
        self._figures[runner.session_id] = Figures(
            runner.sim_time_s, runner.progress, runner.scene, runner.behaviour
        )

    # --- answers -------------------------------------------------------------------------

    def view_shown(self, session_id: str) -> None:
        """The participant's page says its 3D view shows the scene: the session's running
        mission may raise questions from now on (a mission started again waits for the
        page to say it again)."""
        runner = self._runners.get(session_id)
        if runner is not None and runner.alive:
            runner.view_shown()

    def answer(
        self,
        session_id: str,
        query_id: str,
        ratings: dict[str, int],
        preferred: Behaviour,
        source: Literal["rest", "viewer"],
    ) -> None:
        """Store an answer and hand it to the waiting mission.

        Raises:
            db.live_loop.QueryConflict: the query is not pending in this session.
        """
        # Stored (and so acknowledged) first, then handed to the mission: an answer the
        # mission never receives (it stopped, its worker died) is flown when it continues.
        record_answer(self._database, session_id, query_id, ratings, preferred, source)
        runner = self._runners.get(session_id)
        if runner is not None and runner.alive:
            runner.submit_answer(query_id, preferred)
            view = self._viewers.get(session_id)
            if view is not None:
                view.show_ratings(ratings)

    def preview(self, session_id: str, query_id: str, preferred: Behaviour) -> bool:
        """Draw the ghost of ``preferred`` in the session's 3D view while ``query_id``
        is open there; False when it is not (answered, expired, no view)."""
        view = self._viewers.get(session_id)
        return view is not None and view.show_ghost(query_id, preferred)

    # --- ending --------------------------------------------------------------------------

    @contextmanager
    def ending(self, session_id: str) -> Iterator[Figures | None]:
        """Stop the session's mission for good (it is being finished) and yield where
        it had got to; if the ``with`` block fails, the session may start again."""
        with self._lock:
            self._ending.add(session_id)
        try:
            yield self._release(session_id)
        except BaseException:
            with self._lock:
                self._ending.discard(session_id)
            raise

    def stop(self, session_id: str) -> None:
        """Stop a session's mission and view for good, without changing its state
        (withdrawal)."""
        with self._lock:
            self._ending.add(session_id)
        self._release(session_id)
        self._presence.forget(session_id)

    def _release(self, session_id: str) -> Figures | None:
        """Stop the session's mission (waiting until its data is written) and close its
        view; returns where the mission had got to (None if it never ran here)."""
        with self._lock:
            runner = self._runners.pop(session_id, None)
            view = self._viewers.pop(session_id, None)
            other = self._stopping.get(session_id)
            done = threading.Event()
            if runner is not None:
                self._stopping[session_id] = done
        try:
            if runner is not None:
                runner.stop(STOP_WAIT_S)
                self._remember(runner)
            elif other is not None:  # being paused: wait for its data
                other.wait(STOP_WAIT_S)
            if view is not None:
                view.close()
        finally:
            if runner is not None:
                with self._lock:
                    self._stopping.pop(session_id, None)
                done.set()
        return self._figures.get(session_id)

    def reap_idle(self) -> list[str]:
        """Pause every running session whose participant has been away (no poll, no
        view client) for ``PLBA_IDLE_PAUSE_S``, or whose page went away
        :data:`PAGE_GONE_PAUSE_S` ago with its 3D view disconnected, and release
        missions that died without ending their session; returns the paused sessions'
        ids."""
        now = self._presence.now()
        with self._lock:
            if self._closed:
                return []
            dead = [sid for sid, r in self._runners.items() if not r.alive]
            idle: dict[str, str] = {}
            for sid, r in self._runners.items():
                if not r.alive:
                    continue
                if self._presence.gone(sid, now, PAGE_GONE_PAUSE_S):
                    idle[sid] = "page_left"
                elif self._presence.absent_s(sid, now) >= self._settings.idle_pause_s:
                    idle[sid] = "idle"
        for session_id in dead:
            self._release(session_id)
        for session_id, why in idle.items():
            self._pause(session_id, why)
        return list(idle)

    def _pause(self, session_id: str, why: str) -> None:
        with self._lock:
            self._paused.add(session_id)
        figures = self._release(session_id)
        if records.get_session(self._database, session_id)["state"] != "running":
            return  # it ended meanwhile
        self._presence.forget(session_id)
        records.add_session_event(
            self._database,
            session_id,
            PAUSED,
            {
                "sim_time_s": None if figures is None else figures.sim_time_s,
                "idle_s": self._settings.idle_pause_s,
                "why": why,
            },
        )
        logger.info("session %s paused (%s): its participant has gone", session_id, why)

    def shutdown(self, timeout_s: float = 60.0) -> bool:
        """Stop the reaper, every mission (their data is flushed) and every viewer.

        Each session whose mission ran is left paused (:meth:`_paused_by_shutdown`): still
        ``running``, its open question withdrawn, its mission state saved, and a
        ``session_paused`` event ``{"why": "shutdown"}``; its page starts it again when
        the console is back (``session_resumed`` ``{"after": "restart"}``).

        Returns:
            True when every mission thread has ended (so the database may be closed).
        """
        with self._lock:
            self._closed = True
            reaper, self._reaper = self._reaper, None
            runners = list(self._runners.values())
            viewers = list(self._viewers.values())
            self._viewers.clear()
        if reaper is not None:
            reaper.stop()
        running = [r for r in runners if r.alive]
        for runner in runners:
            runner.request_stop()
        for runner in runners:
            runner.stop(timeout_s)
        for view in viewers:
            view.close()
        for runner in running:
            if not runner.alive:
                self._paused_by_shutdown(runner)
        with self._lock:
            stopping = dict(self._stopping)  # being paused or finished by another thread
        alive = [sid for sid, done in stopping.items() if not done.wait(timeout_s)]
        alive += [r.session_id for r in runners if r.alive]
        if alive:
            logger.warning("missions still running at shutdown: %s", ", ".join(alive))
        return not alive

    def _paused_by_shutdown(self, runner: LiveMission) -> None:
        """Record that the shutdown paused the session of ``runner`` (stopped, its rows
        written), unless it ended as it stopped (a failed last write aborts it)."""
        session_id = runner.session_id
        try:
            if records.get_session(self._database, session_id)["state"] != "running":
                return
            records.add_session_event(
                self._database,
                session_id,
                PAUSED,
                {"sim_time_s": runner.sim_time_s, "why": "shutdown"},
            )
        except Exception:  # the other sessions are still paused, and Ray still stopped
            logger.exception("session %s: recording its pause at shutdown failed", session_id)
            return
        logger.info("session %s paused: the console is shutting down", session_id)
