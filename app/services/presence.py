"""Whether a running session's participant is still there, and a periodic worker.

A participant is *present* while their session page polls (any call that starts or
keeps the mission, :meth:`~app.services.live.LiveRuns.seen`) or
while their 3D view has a websocket client. The live runs pause a session
whose participant has been absent for ``PLBA_IDLE_PAUSE_S``, and one whose page said it
went away (closed, or hidden) within seconds once its 3D view has no client either
(:meth:`Presence.left`, :meth:`Presence.gone`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

logger = logging.getLogger(__name__)


class Presence:
    """When each session's participant was last seen, and their connected views.

    Args:
        clock: monotonic seconds (injected so tests can move time).
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._seen: dict[str, float] = {}
        self._clients: dict[str, int] = {}
        self._left: dict[str, float] = {}

    def now(self) -> float:
        return self._clock()

    def seen(self, session_id: str) -> None:
        """The participant just polled. (A poll does not bring back a page that left:
        one may have been in flight as the tab closed; see :meth:`back`.)"""
        with self._lock:
            self._seen[session_id] = self._clock()

    def back(self, session_id: str) -> None:
        """The participant's page is back (visible again, starting, or its 3D view
        connected)."""
        with self._lock:
            self._seen[session_id] = self._clock()
            self._left.pop(session_id, None)

    def left(self, session_id: str) -> None:
        """The participant's page said it went away (closed, or hidden)."""
        with self._lock:
            self._left[session_id] = self._clock()

    def gone(self, session_id: str, now: float, grace_s: float) -> bool:
        """Whether the page left at least ``grace_s`` before ``now``, has not polled
        since, and no 3D-view client of the session is connected."""
        with self._lock:
            since = self._left.get(session_id)
            if since is None or self._clients.get(session_id, 0) > 0:
                return False
            return now - since >= grace_s

    @contextmanager
    def connected(self, session_id: str) -> Iterator[None]:
        """A view client of the session is connected for the ``with`` block; the
        absence counts from its end."""
        with self._lock:
            self._clients[session_id] = self._clients.get(session_id, 0) + 1
            self._left.pop(session_id, None)
        try:
            yield
        finally:
            with self._lock:
                left = self._clients.pop(session_id, 1) - 1
                if left > 0:
                    self._clients[session_id] = left
                self._seen[session_id] = self._clock()

    def clients(self, session_id: str) -> int:
        with self._lock:
            return self._clients.get(session_id, 0)

    def absent_s(self, session_id: str, now: float) -> float:
        """Seconds since the participant was last seen at ``now`` (0 while a view
        client is connected, or when they were never seen)."""
        with self._lock:
            if self._clients.get(session_id, 0) > 0:
                return 0.0
            return max(0.0, now - self._seen.get(session_id, now))

    def forget(self, session_id: str) -> None:
        with self._lock:
            self._seen.pop(session_id, None)
            self._left.pop(session_id, None)


class Periodic:
    """Calls ``work`` every ``period_s`` seconds in a daemon thread until stopped
    (an exception in ``work`` is logged; the next period runs again).

    Args:
        period_s: wall seconds between calls.
        work: what to call.
        name: the thread's name.
    """

    def __init__(self, period_s: float, work: Callable[[], object], name: str) -> None:
        self.period_s = period_s
        self._work = work
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self._work()
            except Exception:
                logger.exception("%s failed", self._thread.name)
