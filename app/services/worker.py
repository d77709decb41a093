"""Session workers: each session's mission, its viser server and its runner
(:class:`SessionWorker`) in a Ray actor (:class:`SessionHost`, hosting one session or
a few, ``PLBA_RAY_SESSIONS_PER_WORKER``), driven from the console's process by
:mod:`app.services.ray_sessions`.

The worker never touches the database and never loads torch: its runner writes through
an :class:`OutboxSink` and predicts through a :class:`RemotePreference`, both of which
put numbered items in the worker's :class:`Outbox`. The console drains the outbox
(:meth:`SessionWorker.drain`, a long poll), writes each item, answers each request
(with its next drain) and acknowledges what it has applied; an item leaves the
outbox only once acknowledged. Its imports are the runner's (``sim``, numpy, ``db``'s
pure functions, the query policy), viser and ray.
"""

from __future__ import annotations

import itertools
import logging
import os
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.services.runner import History, SessionPlan, SessionRunner
from app.services.sink import SavedProgress
from app.services.types import MissionEnded, MissionStopping, SessionView
from db.mission_state import SavedMission
from models.query import QueryPolicy
from sim.behaviour import Behaviour
from sim.protocols import PreferenceEstimate
from sim.site_cache import SharedSite, builds, install, shared_site, site_key

logger = logging.getLogger(__name__)

Item = tuple[int, str, tuple[Any, ...]]
"""An outbox item: its number (from 1, in the order put), its kind and its arguments."""

OPEN_WAIT_S = 120.0
"""Longest a call to a hosted session waits for the session to be built."""
REQUEST_POLL_S = 0.5
"""Wall seconds between checks, while a request waits for its reply, that the mission is
not stopping."""


class RemoteFailure(RuntimeError):
    """A request failed in the console's process (its exception's type and message)."""


LAZY_KINDS = frozenset({"decision", "flush", "event"})
"""Outbox items the console may take late (stored rows nobody waits for): a drain does
not return for them before its wait is over, so they travel in batches. Every other kind
(a request the mission waits on, a question the page must show, an answer learned, a
failure, the end) returns a waiting drain at once, with whatever is queued."""

Reply = tuple[int, bool, Any]
"""The console's reply to a request: its id, whether it succeeded, and its value (or
why it failed)."""


class Outbox:
    """The worker's numbered items for the console, kept until acknowledged."""

    def __init__(self) -> None:
        self._changed = threading.Condition()
        self._items: list[Item] = []
        self._numbers = itertools.count(1)

    def put(self, kind: str, *args: Any) -> int:
        """Queue an item; returns its number."""
        with self._changed:
            number = next(self._numbers)
            self._items.append((number, kind, args))
            if kind not in LAZY_KINDS:
                self._changed.notify_all()
        return number

    def take(self, acked: int, wait_s: float) -> list[Item]:
        """Drop the items numbered up to ``acked`` (applied by the console) and return
        the others: at once when one of them is not of a :data:`LAZY_KINDS` kind, else
        after ``wait_s`` (or sooner, when such an item comes)."""
        with self._changed:
            self._items = [item for item in self._items if item[0] > acked]
            self._changed.wait_for(self._has_urgent, wait_s)
            return list(self._items)

    def _has_urgent(self) -> bool:
        return any(kind not in LAZY_KINDS for _, kind, _ in self._items)

    def __len__(self) -> int:
        with self._changed:
            return len(self._items)


class Requests:
    """Requests to the console that wait for its reply (a prediction, closing a question)."""

    def __init__(self, outbox: Outbox, stopping: threading.Event) -> None:
        self._outbox = outbox
        self._stopping = stopping
        self._lock = threading.Lock()
        self._waiting: dict[int, tuple[threading.Event, list[Any]]] = {}
        self._ids = itertools.count(1)

    def ask(self, name: str, *args: Any, stoppable: bool = True) -> Any:
        """Put the request ``name(*args)`` in the outbox and wait for its reply.

        Raises:
            MissionStopping: ``stoppable`` and the mission stops while it waits.
            RemoteFailure: the console could not answer it.
        """
        done, box = threading.Event(), list[tuple[bool, Any]]()
        with self._lock:
            request_id = next(self._ids)
            self._waiting[request_id] = (done, box)
        try:
            self._outbox.put("request", request_id, name, args)
            while not done.wait(REQUEST_POLL_S):
                if stoppable and self._stopping.is_set():
                    raise MissionStopping(f"stopped while waiting for {name}")
        finally:
            with self._lock:
                self._waiting.pop(request_id, None)
        ok, value = box[0]
        if not ok:
            raise RemoteFailure(value)
        return value

    def deliver(self, request_id: int, ok: bool, value: Any) -> None:
        with self._lock:
            waiting = self._waiting.get(request_id)
        if waiting is not None:
            waiting[1].append((ok, value))
            waiting[0].set()


class OutboxSink:
    """The runner's :class:`~app.services.sink.SessionSink` in a worker: each write is an
    outbox item; closing a question is a request (an answer may have been stored
    first)."""

    def __init__(self, outbox: Outbox, requests: Requests) -> None:
        self._outbox = outbox
        self._requests = requests

    def decision(
        self,
        decision: dict[str, Any],
        trajectory: list[dict[str, Any]],
        saved: SavedProgress | None,
    ) -> None:
        self._outbox.put("decision", decision, trajectory, saved)

    def flush(self, trajectory: list[dict[str, Any]], sim_time_s: float) -> None:
        self._outbox.put("flush", trajectory, sim_time_s)

    def event(self, kind: str, payload: dict[str, Any]) -> None:
        self._outbox.put("event", kind, payload)

    def failure(self, kind: str, cause: dict[str, Any]) -> None:
        self._outbox.put("failure", kind, cause)

    def open_query(self, query: dict[str, Any]) -> None:
        self._outbox.put("open_query", query)

    def close_query(self, query_id: str, *, withdraw: bool) -> Behaviour | None:
        # A stopping mission still needs the answer: it waits for it.
        answer: Behaviour | None = self._requests.ask(
            "close_query", query_id, withdraw, stoppable=False
        )
        return answer

    def learn(
        self, query_id: str, descriptors: list[float], preferred: Behaviour, scene: str
    ) -> None:
        self._outbox.put("learn", query_id, descriptors, preferred, scene)


class RemotePreference:
    """The session's learner as its mission sees it (a ``PreferenceSource``): each
    prediction is a request the console answers from the condition's learner."""

    def __init__(self, requests: Requests) -> None:
        self._requests = requests

    def predict(self, descriptors: NDArray[np.float64], *, scene: str) -> PreferenceEstimate:
        estimate: PreferenceEstimate = self._requests.ask(
            "predict", np.asarray(descriptors, dtype=np.float64), scene
        )
        return estimate


@dataclass(frozen=True)
class Drained:
    """What one drain returns: the items not yet acknowledged and where the mission is.

    Attributes:
        items: the outbox's items, oldest first.
        running: the mission's thread is alive (False: it has ended; once its items
            are applied, the worker may go).
        address: ``(host, port)`` of the session's viser server (None without one).
        figures: ``sim_time_s``, ``progress``, ``scene``, ``behaviour``, ``notice``,
            ``awaiting_view``.
    """

    items: list[Item]
    running: bool
    address: tuple[str, int] | None
    figures: dict[str, Any]


class SessionWorker:
    """One session in a Ray worker process (hosted by a :class:`SessionHost`): its viser
    server (bound to the node's own address, never to every interface) and its runner,
    started by :meth:`start`.

    Args:
        plan: what the session's mission and view are built from.
        with_view: give the session its viser server.
        host: the address its viser server binds (None: the node's,
            ``ray.util.get_node_ip_address()``).
        site: the study's site as the console built it once (from Ray's object store);
            None: this process builds it.
    """

    def __init__(
        self,
        plan: SessionPlan,
        with_view: bool,
        host: str | None = None,
        site: SharedSite | None = None,
    ) -> None:
        self.plan = plan
        config = plan.mission
        if site is not None:
            key = site_key(config.seed, scene_types=config.scene_types, size_m=config.size_m)
            install(site, key)
        self._stopping = threading.Event()
        self._outbox = Outbox()
        self._requests = Requests(self._outbox, self._stopping)
        self._view: Any = None
        self._runner: SessionRunner | None = None
        if with_view:
            from app.viewer.scene import SessionViewer

            if host is None:
                import ray

                host = str(ray.util.get_node_ip_address())  # type: ignore[no-untyped-call]
            site = shared_site(config.seed, scene_types=config.scene_types, size_m=config.size_m)
            self._view = SessionViewer(site.site, config.num_drones, host=host, title=plan.title)

    def start(self, saved: SavedMission | None, history: History) -> None:
        """Start the mission (continued from ``saved`` when given)."""
        if self._runner is not None:
            raise RuntimeError(f"session {self.plan.session_id!r} has started on this worker")
        view: SessionView | None = self._view
        runner = SessionRunner(
            sink=OutboxSink(self._outbox, self._requests),
            session_id=self.plan.session_id,
            mission_config=self.plan.mission,
            runner_config=self.plan.runner,
            preference=RemotePreference(self._requests),
            policy=QueryPolicy(**self.plan.policy),
            saved=saved,
            history=lambda: history,
            view=view,
            on_end=self._on_end,
        )
        # Started before it is seen: a drain (on another of the actor's threads) that
        # found it built but its thread not yet alive would report the mission over, and
        # the console would let go of a session that never flew.
        runner.start()
        self._runner = runner
        if self._stopping.is_set():  # asked to stop while it started
            runner.request_stop()

    def _on_end(self, session_id: str, state: MissionEnded) -> None:
        self._outbox.put("end", state)

    # --- the console's side -------------------------------------------------------------

    def drain(self, acked: int, wait_s: float, replies: Sequence[Reply] = ()) -> Drained:
        """The items after ``acked`` (the last the console applied), waiting up to
        ``wait_s`` for one the console should not keep waiting (:meth:`Outbox.take`),
        and where the mission is. ``replies`` answer the requests of the last drain
        (as :meth:`deliver` does, without a call of their own)."""
        for request_id, ok, value in replies:
            self._requests.deliver(request_id, ok, value)
        items = self._outbox.take(acked, wait_s)
        runner = self._runner
        figures: dict[str, Any] = {}
        if runner is not None:
            figures = {
                "sim_time_s": runner.sim_time_s,
                "progress": runner.progress,
                "scene": runner.scene,
                "behaviour": runner.behaviour,
                "notice": runner.notice,
                "awaiting_view": runner.awaiting_view,
            }
        view = self._view
        return Drained(
            items=items,
            running=runner is None or runner.alive,
            address=None if view is None else view.address,
            figures=figures,
        )

    def submit_answer(self, query_id: str, preferred: Behaviour) -> None:
        if self._runner is not None:
            self._runner.submit_answer(query_id, preferred)

    def view_shown(self) -> None:
        if self._runner is not None:
            self._runner.view_shown()

    def show_ghost(self, query_id: str, preferred: Behaviour) -> bool:
        return self._view is not None and bool(self._view.show_ghost(query_id, preferred))

    def show_ratings(self, ratings: dict[str, int]) -> None:
        if self._view is not None:
            self._view.show_ratings(ratings)

    def request_stop(self) -> None:
        """Ask the mission to stop; it writes its last rows through the outbox."""
        self._stopping.set()
        if self._runner is not None:
            self._runner.request_stop()

    def close_view(self) -> None:
        view, self._view = self._view, None
        if view is not None:
            view.close()


class SessionHost:
    """A Ray actor hosting the sessions the console places on it (each a
    :class:`SessionWorker`; ``PLBA_RAY_SESSIONS_PER_WORKER`` at most), so that sessions
    can share one worker process: its imports, and Ray's own per-process cost.

    Every method but :meth:`open` names its session. Calls to a threaded actor may run
    in any order, so each waits (up to :data:`OPEN_WAIT_S`) until its session's
    :meth:`open` has built it.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._sessions: dict[str, SessionWorker] = {}
        self._opened: dict[str, threading.Event] = {}

    def _opened_event(self, session_id: str) -> threading.Event:
        with self._lock:
            return self._opened.setdefault(session_id, threading.Event())

    def _session(self, session_id: str) -> SessionWorker:
        if not self._opened_event(session_id).wait(OPEN_WAIT_S):
            raise RuntimeError(f"session {session_id!r} was not opened on this worker")
        with self._lock:
            return self._sessions[session_id]

    def open(
        self,
        plan: SessionPlan,
        with_view: bool,
        host: str | None = None,
        site: SharedSite | None = None,
    ) -> None:
        """Build the session (its view listening) here; :meth:`start` starts it."""
        worker = SessionWorker(plan, with_view, host, site)
        with self._lock:
            self._sessions[plan.session_id] = worker
        self._opened_event(plan.session_id).set()

    def start(self, session_id: str, saved: SavedMission | None, history: History) -> None:
        self._session(session_id).start(saved, history)

    def drain(
        self, session_id: str, acked: int, wait_s: float, replies: Sequence[Reply] = ()
    ) -> Drained:
        return self._session(session_id).drain(acked, wait_s, replies)

    def submit_answer(self, session_id: str, query_id: str, preferred: Behaviour) -> None:
        self._session(session_id).submit_answer(query_id, preferred)

    def view_shown(self, session_id: str) -> None:
        self._session(session_id).view_shown()

    def show_ghost(self, session_id: str, query_id: str, preferred: Behaviour) -> bool:
        return self._session(session_id).show_ghost(query_id, preferred)

    def show_ratings(self, session_id: str, ratings: dict[str, int]) -> None:
        self._session(session_id).show_ratings(ratings)

    def request_stop(self, session_id: str) -> None:
        self._session(session_id).request_stop()

    def close_view(self, session_id: str) -> None:
        self._session(session_id).close_view()

    def close(self, session_id: str) -> None:
        """Forget the session (its drain has ended): its mission is stopped, its view
        closed."""
        worker = self._session(session_id)
        worker.request_stop()
        worker.close_view()
        with self._lock:
            self._sessions.pop(session_id, None)
            self._opened.pop(session_id, None)

    def loaded(self, module: str) -> bool:
        """Whether ``module`` is imported in this worker's process (tests: never torch)."""
        return module in sys.modules

    def site_builds(self) -> int:
        """Sites this worker's process generated itself (0 when the console's were
        installed)."""
        return builds()

    def pid(self) -> int:
        return os.getpid()

    def node_id(self) -> str:
        """The Ray node this worker runs on (where its resources placed it)."""
        import ray

        return str(ray.get_runtime_context().get_node_id())
