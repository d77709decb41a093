"""Pilot runs: scripted participants (:mod:`app.bot`) started from the dashboard.

Each bot runs in its own thread of the console's process and talks to the
console over HTTP at its own base URL, exactly as ``python -m app.bot --pilot``
would: it creates its session with the admin token and ``"pilot": true``, so the
session is served like a real one but trains no model and takes no turn in the
real participants' condition assignment.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

import httpx

from app.bot import BotConfig, BotResult, run_bot
from app.core.ids import new_id

logger = logging.getLogger(__name__)


@dataclass
class PilotRun:
    """One pilot: N bots of one study."""

    pilot_id: str
    study_id: str
    results: list[BotResult]
    threads: list[threading.Thread] = field(default_factory=list)

    @property
    def running(self) -> int:
        return sum(1 for t in self.threads if t.is_alive())


class PilotRunner:
    """Starts and remembers the pilot runs of the process.

    Args:
        base_url: where the console answers (its own loopback URL).
        admin_token: the experimenter token the bots create sessions with.
    """

    def __init__(self, base_url: str, admin_token: str) -> None:
        self._base_url = base_url
        self._admin_token = admin_token
        self._lock = threading.Lock()
        self._runs: dict[str, PilotRun] = {}

    def start(self, study_id: str, sessions: int, *, speed: float, max_queries: int) -> PilotRun:
        """Start ``sessions`` bots on ``study_id``; returns at once."""
        pilot_id = new_id("pilot")
        run = PilotRun(pilot_id, study_id, [BotResult() for _ in range(sessions)])
        config = BotConfig(
            base_url=self._base_url,
            admin_token=self._admin_token,
            study_id=study_id,
            speed=speed,
            max_queries=max_queries,
            poll_s=0.2,
            max_wall_s=600.0,
            seed=len(self._runs),
            pilot=True,
        )

        def work(i: int) -> None:
            try:
                run.results[i] = run_bot(config, i)
            except (httpx.HTTPError, KeyError, ValueError) as exc:
                logger.warning("pilot %s bot %d failed: %r", pilot_id, i, exc)
                run.results[i].errors.append(f"{type(exc).__name__}: {exc}")

        for i in range(sessions):
            thread = threading.Thread(target=work, args=(i,), name=f"{pilot_id}-{i}", daemon=True)
            run.threads.append(thread)
        with self._lock:
            self._runs[pilot_id] = run
        for thread in run.threads:
            thread.start()
        logger.info("pilot %s: %d bots on study %s", pilot_id, sessions, study_id)
        return run

    def runs(self, study_id: str | None = None) -> list[PilotRun]:
        with self._lock:
            runs = list(self._runs.values())
        return [r for r in runs if study_id is None or r.study_id == study_id]
