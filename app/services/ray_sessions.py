"""Sessions on Ray: each running session's mission and viser server in a Ray actor
(:class:`app.services.worker.SessionWorker`), placed by Ray on any node of the cluster;
this process keeps HTTP, the websocket relay, the learners and the database.

:class:`RaySessions` is the console's :class:`~app.services.launch.SessionExecutor` when
``PLBA_EXECUTOR=ray``: it starts a local Ray on this machine's cores (``PLBA_RAY_ADDRESS``
empty; its workers' viser servers listen on 127.0.0.1) or joins a cluster (each worker's
viser server listens on its node's address, ``ray.util.get_node_ip_address()``), and
builds each session's :class:`RayMission` and :class:`RayView`, the
:class:`~app.services.types.LiveMission` and :class:`~app.services.types.LiveView` that
:class:`~app.services.live.LiveRuns` holds, as it holds a thread's.

One drain thread per running session long-polls its worker's outbox
(:meth:`SessionWorker.drain`), applies each item in order through a
:class:`~app.services.sink.DatabaseSink` (a decision with its trajectory and mission
state in one transaction, as in this process), answers its requests (predictions from
the condition's learner, closing a question) and acknowledges what it applied: an item
leaves the worker only once it is stored. A worker that dies (its process or node
lost) is found by the drain (:class:`ray.exceptions.RayActorError`) and started again
from the session's saved state, as after a restart of the console: the decisions keep
their numbering, an acknowledged answer is flown, a question left open is asked again,
and the participant's 3D view reconnects through the relay to the new viser server.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
from typing import TYPE_CHECKING, Any

import ray
from ray.exceptions import GetTimeoutError, RayActorError

from app.core.config import session_resources
from app.services.runner import History, SessionPlan, read_history
from app.services.sink import DatabaseSink
from app.services.types import MissionEnd, MissionEnded
from app.services.worker import Drained, Item, Reply, SessionHost
from db import Database, records
from db import live_loop as store
from db import mission_state as saved_missions
from db.failures import failure_payload
from sim.behaviour import Behaviour
from sim.records import MissionConfig
from sim.site_cache import SiteKey, shared_site, site_key

if TYPE_CHECKING:
    from app.services.learner import StudyLearner

logger = logging.getLogger(__name__)

DRAIN_WAIT_S = 0.5
"""Longest a drain waits before it returns with the mission's figures (and the rows
queued meanwhile): about twice a second while nothing else brings it back, which
keeps the status a page polls within half a second of the mission."""
DRAIN_TIMEOUT_S = 30.0
"""A drain that has not returned after this long is given up (and made again)."""
CALL_TIMEOUT_S = 5.0
"""Longest wait for a worker's answer to the console (a ghost drawn, its address)."""
MAX_RESTARTS = 3
"""Workers a session may lose before it ends aborted."""
LOCAL_VISER_HOST = "127.0.0.1"
"""Where the viser servers of a Ray on this machine listen (only this machine reaches
them; the relay connects there)."""
SESSION_CPUS = 0.0
"""CPUs a session worker reserves (a mission at speed 1 uses a small share of a core;
Ray spreads the workers over the nodes)."""


class RaySessions:
    """Runs each session in a Ray actor.

    Args:
        address: the cluster to join (``PLBA_RAY_ADDRESS``); empty: start a local Ray on
            this machine's cores, stopped by :meth:`close`. A Ray already started in this
            process (a test's) is used as it is and left running. A cluster joined is
            left running at :meth:`close` (this process only disconnects from it).
        sessions_per_worker: sessions one worker hosts at most.
        resources: Ray custom resources each worker requests
            (``PLBA_RAY_SESSION_RESOURCES``): Ray places the workers only on the nodes
            that have them (none: on any node).
    """

    def __init__(
        self,
        address: str = "",
        sessions_per_worker: int = 8,
        resources: dict[str, float] | None = None,
    ) -> None:
        if sessions_per_worker < 1:
            raise ValueError(f"sessions_per_worker must be >= 1, got {sessions_per_worker!r}")
        self._resources = session_resources(resources or {}, name="resources")
        self._per_worker = sessions_per_worker
        self._owned = False
        if not ray.is_initialized():
            # A local Ray gets the cores this process may run on (taskset, a container's
            # cpuset), not every core of the machine, which is what Ray counts itself.
            joins = address or os.environ.get("RAY_ADDRESS")
            cpus = None if joins else len(os.sched_getaffinity(0))
            _init_keeping_sigterm(address=address or None, num_cpus=cpus, include_dashboard=False)
            self._owned = True
        # On a cluster each worker binds its node's address (None: the worker asks Ray).
        self._viser_host = None if address else LOCAL_VISER_HOST
        self._host_class = ray.remote(SessionHost)
        self._sites: dict[SiteKey, Any] = {}
        self._lock = threading.Lock()
        self._hosts: list[_Host] = []

    def site(self, mission: MissionConfig) -> Any:
        """The study's site in Ray's object store, put there once from this process's
        cache (:func:`sim.site_cache.shared_site`): every worker of the study gets it
        instead of generating it."""
        key = site_key(mission.seed, scene_types=mission.scene_types, size_m=mission.size_m)
        with self._lock:
            ref = self._sites.get(key)
            if ref is None:
                shared = shared_site(key[0], scene_types=key[1], size_m=key[2])
                ref = self._sites[key] = ray.put(shared)
            return ref

    def place(self, plan: SessionPlan, with_view: bool) -> Any:
        """The worker the session runs on: one with room for it, or a new one; the
        session is built there now (its viser server with it)."""
        site = self.site(plan.mission)
        with self._lock:
            host = next((h for h in self._hosts if h.sessions < self._per_worker), None)
            if host is None:
                host = _Host(
                    self._host_class.options(  # type: ignore[attr-defined]
                        num_cpus=SESSION_CPUS,
                        resources=self._resources,
                        max_concurrency=4 + 4 * self._per_worker,
                        scheduling_strategy="SPREAD",
                        # Its own pool of worker processes: never one that ran a torch task.
                        runtime_env={"env_vars": {"PLBA_SESSION_WORKER": "1"}},
                    ).remote()
                )
                self._hosts.append(host)
            host.sessions += 1
        host.actor.open.remote(plan, with_view, self._viser_host, site)
        return host.actor

    def release(self, actor: Any, session_id: str) -> None:
        """The session has left its worker (its drain ended); a worker left with no
        session is ended."""
        with self._lock:
            host = next((h for h in self._hosts if h.actor is actor), None)
            if host is not None:
                host.sessions -= 1
                if host.sessions > 0:
                    actor.close.remote(session_id)
                    return
                self._hosts.remove(host)
        _kill(actor)

    def lost(self, actor: Any) -> None:
        """The worker died: no session is placed on it any more."""
        with self._lock:
            self._hosts = [h for h in self._hosts if h.actor is not actor]
        _kill(actor)

    def build(
        self,
        database: Database,
        plan: SessionPlan,
        *,
        learner: StudyLearner,
        with_view: bool,
        on_end: MissionEnd,
    ) -> tuple[RayMission, RayView | None]:
        mission = RayMission(
            self, database, plan, learner=learner, with_view=with_view, on_end=on_end
        )
        return mission, (RayView(mission) if with_view else None)

    def close(self) -> None:
        if self._owned and ray.is_initialized():
            ray.shutdown()


def _init_keeping_sigterm(**options: Any) -> None:
    """``ray.init(**options)``, keeping the process's SIGTERM handler.

    ``ray.init`` on the main thread replaces it with one that calls ``sys.exit``. Under
    uvicorn (``python -m app``, whose lifespan starts Ray) a SIGTERM (``docker stop``)
    then never reached uvicorn: the ``SystemExit`` raised in the event loop cancelled the
    server and its lifespan instead of a graceful shutdown, logged tracebacks, and the
    process died of SIGABRT on its way out (exit code -6; 134 in Docker). With uvicorn's
    handler back, SIGTERM shuts down as Ctrl-C does: requests are finished, the lifespan
    pauses and persists the sessions and stops Ray, and uvicorn exits by the signal.
    """
    previous = signal.getsignal(signal.SIGTERM)
    ray.init(**options)
    # A handler installed outside Python (None) cannot be put back; off the main thread
    # (a test's lifespan) Ray leaves the handler alone.
    if previous is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, previous)


class _Host:
    """A session worker and how many sessions are placed on it."""

    def __init__(self, actor: Any) -> None:
        self.actor = actor
        self.sessions = 0


def _kill(actor: Any) -> None:
    try:
        ray.kill(actor, no_restart=True)
    except Exception:  # Ray itself is going (the console shuts down)
        logger.debug("a session worker could not be killed")


class RayMission:
    """A session's mission on a Ray worker, as the console drives it (a
    :class:`~app.services.types.LiveMission`)."""

    def __init__(
        self,
        sessions: RaySessions,
        database: Database,
        plan: SessionPlan,
        *,
        learner: StudyLearner,
        with_view: bool,
        on_end: MissionEnd,
    ) -> None:
        self._sessions = sessions
        self._database = database
        self._plan = plan
        self._with_view = with_view
        self._learner = learner
        self._preference = learner.for_session(plan.session_id)
        self._sink = DatabaseSink(database, plan.session_id, plan.study_id, learner)
        self.session_id = plan.session_id
        self._on_end = on_end
        saved = saved_missions.load(database, plan.session_id)
        self.sim_time_s = 0.0 if saved is None else saved.sim_time_s
        self.progress = 0.0 if saved is None else saved.progress
        self.scene: str | None = None
        self.behaviour: Behaviour | None = None
        self.notice: str | None = None
        self.awaiting_view = plan.runner.wait_for_view
        self.restarts = 0
        self._ended = False
        """Whether the worker's mission has ended the session (an applied ``end``)."""
        self._learned: set[str] = set()
        """Queries whose answer the learner was handed (an applied ``learn`` item)."""
        self.address: tuple[str, int] | None = None
        """Where the worker's viser server listens (None until it has reported)."""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._actor = sessions.place(plan, with_view)

    @property
    def actor(self) -> Any:
        """The actor hosting the session now (another one after a restart)."""
        return self._actor

    # --- LiveMission ---------------------------------------------------------------------

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Start the mission on its worker, from the session's state as stored now."""
        self._start_worker()
        self._thread = threading.Thread(
            target=self._drain_loop, name=f"drain-{self.session_id}", daemon=True
        )
        self._thread.start()

    def ready(self, timeout_s: float) -> bool:
        """Wait until the worker has built the session's view and runs its mission (its
        first drain), or its drain has ended."""
        return self._ready.wait(timeout_s)

    def request_stop(self) -> None:
        self._stop.set()
        self.call("request_stop")

    def stop(self, timeout_s: float = 60.0) -> None:
        """Stop the mission and wait until its last rows are stored."""
        self.request_stop()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def submit_answer(self, query_id: str, preferred: Behaviour) -> None:
        self.call("submit_answer", query_id, preferred)

    def view_shown(self) -> None:
        self.call("view_shown")

    # --- the worker ----------------------------------------------------------------------

    def _start_worker(self) -> History:
        saved = saved_missions.load(self._database, self.session_id)
        history = read_history(self._database, self.session_id)
        self._actor.start.remote(self.session_id, saved, history)
        return history

    def call(self, method: str, *args: Any) -> Any:
        """Call the session on its worker without waiting (a dead worker is the drain's
        to find)."""
        with self._lock:
            actor = self._actor
        return getattr(actor, method).remote(self.session_id, *args)

    def ask(self, method: str, *args: Any) -> Any:
        """Call the worker and wait up to :data:`CALL_TIMEOUT_S` for its answer.

        Raises:
            ray.exceptions.RayError: the worker is gone or did not answer in time.
        """
        return ray.get(self.call(method, *args), timeout=CALL_TIMEOUT_S)

    def _drain_loop(self) -> None:
        acked = 0
        replies: list[Reply] = []
        try:
            while True:
                try:
                    drained: Drained = ray.get(
                        self.call("drain", acked, DRAIN_WAIT_S, replies),
                        timeout=DRAIN_TIMEOUT_S,
                    )
                    replies = []
                except GetTimeoutError:
                    logger.warning("session %s: its worker did not drain in time", self.session_id)
                    continue
                except RayActorError as exc:
                    if self._stop.is_set():
                        return  # it died while stopping: its saved state stays
                    if not self._restart(exc):
                        self._end("aborted")
                        return
                    acked, replies = 0, []
                    continue
                self._figures(drained)
                self._ready.set()
                for item in drained.items:
                    if not self._apply(item, replies):
                        self._stop.set()
                        self._end("aborted")
                        return
                    acked = item[0]
                if not drained.running and not drained.items:
                    if not self._stop.is_set() and not self._ended:
                        logger.warning(
                            "session %s: its worker's mission stopped without ending",
                            self.session_id,
                        )
                    return
        except Exception:
            logger.exception("session %s: draining its worker failed", self.session_id)
            self._end("aborted")
        finally:
            self.address = None
            self._ready.set()
            self._sessions.release(self._actor, self.session_id)

    def _figures(self, drained: Drained) -> None:
        if drained.address is not None:
            self.address = drained.address
        figures = drained.figures
        if figures:
            self.sim_time_s = float(figures["sim_time_s"])
            self.progress = float(figures["progress"])
            self.scene = figures["scene"]
            self.behaviour = figures["behaviour"]
            self.notice = figures["notice"]
            self.awaiting_view = bool(figures["awaiting_view"])

    def _apply(self, item: Item, replies: list[Reply]) -> bool:
        """Store one outbox item (or answer it: the reply goes to ``replies``, which the
        next drain carries); False when a write failed (the session ends aborted, as a
        mission whose write fails in this process)."""
        _, kind, args = item
        if kind == "request":
            replies.append(self._answer(*args))
            return True
        if kind == "end":
            self._ended = True
            self._end(args[0])
            return True
        try:
            getattr(self._sink, kind)(*args)
            if kind == "learn":
                self._learned.add(args[0])
        except Exception as exc:
            logger.exception("session %s: storing its %s failed", self.session_id, kind)
            self._sink.failure(
                "flush_failed" if kind == "flush" else "mission_failed",
                failure_payload(exc, sim_time_s=self.sim_time_s, stored=kind),
            )
            return False
        return True

    def _answer(self, request_id: int, name: str, args: tuple[Any, ...]) -> Reply:
        try:
            if name == "predict":
                descriptors, scene = args
                value: Any = self._preference.predict(descriptors, scene=scene)
            elif name == "close_query":
                query_id, withdraw = args
                value = self._sink.close_query(query_id, withdraw=withdraw)
            else:
                raise ValueError(f"request must be predict or close_query, got {name!r}")
        except Exception as exc:
            logger.exception("session %s: its %s request failed", self.session_id, name)
            return request_id, False, f"{type(exc).__name__}: {exc}"
        return request_id, True, value

    def _end(self, state: MissionEnded) -> None:
        try:
            self._on_end(self.session_id, state)
        except Exception as exc:
            logger.exception("session %s: ending it failed", self.session_id)
            self._sink.failure("mission_failed", failure_payload(exc, ending_as=state))

    def _restart(self, exc: BaseException) -> bool:
        """Start a new worker for the session from its saved state; False when it has
        lost :data:`MAX_RESTARTS` already."""
        self.restarts += 1
        self.address = None
        logger.warning(
            "session %s: its worker was lost (%s); restart %d",
            self.session_id,
            type(exc).__name__,
            self.restarts,
        )
        self._sink.failure(
            "worker_lost",
            failure_payload(exc, sim_time_s=self.sim_time_s, restarts=self.restarts),
        )
        if self.restarts > MAX_RESTARTS:
            return False
        # Its open question died with it; the continued mission asks it again.
        self._sessions.lost(self._actor)
        store.expire_all_pending(self._database, self.session_id)
        with self._lock:
            self._actor = self._sessions.place(self._plan, self._with_view)
        self._learn_lost_answers(self._start_worker())
        records.add_session_event(
            self._database, self.session_id, "session_resumed", {"after": "worker_lost"}
        )
        return True

    def _learn_lost_answers(self, history: History) -> None:
        """Hand the learner the answers the lost worker took but had not yet passed on
        (stored and acknowledged, their decision not stored: the new worker flies them
        without learning them again, as after a restart of the console, whose learner
        loads every stored answer)."""
        if not self._plan.runner.learn:
            return
        for stored in history.replay.values():
            query_id = str(stored["id"])
            if stored["state"] != "answered" or query_id in self._learned:
                continue
            descriptors = json.loads(store.get_query(self._database, query_id)["descriptors"])
            preferred = Behaviour.from_array(
                [stored[f"pref_{n}"] for n in records.BEHAVIOUR_COLUMNS]
            )
            self._sink.learn(query_id, descriptors, preferred, str(stored["scene"]))
            self._learned.add(query_id)


class RayView:
    """A session's 3D view on its Ray worker, as the console holds it (a
    :class:`~app.services.types.LiveView`)."""

    def __init__(self, mission: RayMission) -> None:
        self._mission = mission
        self._closed = False

    @property
    def address(self) -> tuple[str, int] | None:
        """Where the worker's viser server listens: the node's address, never a public
        interface (None until the worker has reported, or after a restart until the new
        one has)."""
        return None if self._closed else self._mission.address

    def show_ghost(self, query_id: str, preferred: Behaviour) -> bool:
        try:
            return bool(self._mission.ask("show_ghost", query_id, preferred))
        except ray.exceptions.RayError:
            return False

    def show_ratings(self, ratings: dict[str, int]) -> None:
        self._mission.call("show_ratings", ratings)

    def close(self) -> None:
        self._closed = True
        self._mission.call("close_view")
