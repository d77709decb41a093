"""A small in-process rate limiter (the console runs one process)."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import Any


class RateLimiter:
    """At most ``limit`` hits per key in any ``window_s`` seconds.

    Args:
        limit: hits allowed per window.
        window_s: the sliding window, seconds.
    """

    def __init__(self, limit: int, window_s: float) -> None:
        self.limit = limit
        self.window_s = window_s
        self._hits: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _recent(self, key: str, now: float) -> deque[float]:
        hits = self._hits.setdefault(key, deque())
        while hits and hits[0] <= now - self.window_s:
            hits.popleft()
        return hits

    def retry_after(self, key: str) -> float | None:
        """Seconds until ``key`` may hit again, or None when it may now."""
        now = time.monotonic()
        with self._lock:
            hits = self._recent(key, now)
            if len(hits) < self.limit:
                return None
            return max(1.0, hits[0] + self.window_s - now)

    def hit(self, key: str) -> None:
        now = time.monotonic()
        with self._lock:
            self._record_locked(key, now)

    def take(self, key: str, what: str) -> None:
        """Count one hit of ``key``, or raise :class:`Limited` (naming the limit as
        ``what``) when it has none left; the check and the count are one step, so
        simultaneous requests never pass the limit, and a refused hit is not counted."""
        now = time.monotonic()
        with self._lock:
            hits = self._recent(key, now)
            if len(hits) >= self.limit:
                raise Limited(what, math.ceil(max(1.0, hits[0] + self.window_s - now)))
            self._record_locked(key, now)

    def _record_locked(self, key: str, now: float) -> None:
        self._recent(key, now).append(now)
        if len(self._hits) > 10_000:  # forget idle keys
            for idle in [k for k, v in self._hits.items() if not v]:
                del self._hits[idle]


def client_key(scope: Mapping[str, Any], *, trust_forwarded_for: bool) -> str:
    """The address a rate limit counts a client by.

    The connection's peer address, unless ``trust_forwarded_for`` (the console runs
    behind a reverse proxy): then the last ``X-Forwarded-For`` address, the one the
    proxy itself appended (earlier ones are whatever the client claimed). Behind a
    proxy that is not trusted every visitor shares the proxy's address, and so its
    limits.

    Args:
        scope: the ASGI scope of a request or websocket.
    """
    if trust_forwarded_for:
        forwarded = [
            bytes(v).decode("latin-1")
            for k, v in scope.get("headers", [])
            if k.lower() == b"x-forwarded-for"
        ]
        last = ",".join(forwarded).split(",")[-1].strip()
        if last:
            return last
    client = scope.get("client")
    return str(client[0]) if client else "unknown"


class Limited(Exception):
    """A client went over a limit.

    Attributes:
        what: the limit, in words ("60 consents per hour").
        retry_after_s: whole seconds until the client may try again.
    """

    def __init__(self, what: str, retry_after_s: int) -> None:
        super().__init__(f"over the limit of {what}; try again in {retry_after_s} s")
        self.what = what
        self.retry_after_s = retry_after_s
