"""Helpers shared by the database tests: a database with study ``st1``, a session of it,
raising and answering a query, running many calls at the same moment, and a consent write
that fails."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, TypeVar

from db import Database, participation, records
from db import live_loop as store

BEHAVIOUR = (8.0, 20.0, 4.0, 5.0, 0.5)

T = TypeVar("T")


def study_database(config: dict[str, Any] | None = None) -> Database:
    """A migrated in-memory database holding study ``st1`` (its configuration ``config``)."""
    db = Database(":memory:")
    db.migrate()
    records.create_study(db, "st1", "study", config or {})
    return db


def add_session(
    db: Database,
    session_id: str = "s1",
    *,
    participant_id: str | None = None,
    label: str | None = None,
    condition: str = "plba",
    seed: int = 1,
    pilot: bool = False,
) -> str:
    """Create ``session_id`` of study ``st1`` for ``participant_id`` (default
    ``p-<session_id>``), its token hash ``hash-<session_id>``; returns its id."""
    records.create_session(
        db,
        session_id=session_id,
        participant_id=participant_id or f"p-{session_id}",
        study_id="st1",
        participant_label=label,
        condition=condition,
        seed=seed,
        token_hash=f"hash-{session_id}",
        pilot=pilot,
    )
    return session_id


def open_query(
    db: Database, query_id: str = "q1", session_id: str = "s1", *, scene: str = "park"
) -> None:
    """Raise a pending query in ``session_id`` (its deadline far in the future)."""
    store.open_query(
        db,
        query_id=query_id,
        session_id=session_id,
        study_id="st1",
        decision_idx=0,
        sim_time_s=1.0,
        scene=scene,
        descriptors=[0.3, -0.1],
        features=[0.1, 0.2],
        current=BEHAVIOUR,
        predicted=BEHAVIOUR,
        variance=(1, 1, 1, 1, 1),
        deadline_at="2099-01-01T00:00:00+00:00",
    )


def answer(
    db: Database,
    query_id: str,
    *,
    session_id: str = "s1",
    height: float = 20.0,
    quality: int = 5,
) -> None:
    """Answer ``query_id``: the default behaviour at ``height``, rated ``quality``, 4, 6."""
    store.answer_query(
        db,
        session_id=session_id,
        query_id=query_id,
        ratings={"quality": quality, "progress": 4, "safety": 6},
        preferred=(8.0, height, 4.0, 5.0, 0.5),
        source="rest",
        response_time_s=2.0,
    )


def answered(
    db: Database, query_id: str, session_id: str, *, scene: str = "park", height: float = 20.0
) -> None:
    """Raise ``query_id`` in ``session_id`` and answer it at once."""
    open_query(db, query_id, session_id, scene=scene)
    answer(db, query_id, session_id=session_id, height=height)


def all_at_once(work: Callable[[int], T], count: int, timeout_s: float = 120.0) -> list[T]:
    """``work(0)`` … ``work(count - 1)``, each in a thread of its own, all released by one
    barrier; their results in that order. The timeout (generous: CI machines are loaded)
    only guards against a hang; an error in any thread fails the caller."""
    barrier = threading.Barrier(count, timeout=timeout_s)
    results: dict[int, T] = {}
    errors: list[BaseException] = []
    guard = threading.Lock()

    def run(i: int) -> None:
        try:
            barrier.wait()
            result = work(i)
            with guard:
                results[i] = result
        except BaseException as exc:  # reported to the caller below
            with guard:
                errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(count)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout_s)
    assert not any(t.is_alive() for t in threads), "a thread hung"
    assert not errors, errors
    return [results[i] for i in range(count)]


class ConsentFailed(RuntimeError):
    """The failure :func:`failing_consent` injects."""


def failing_consent(when: str) -> Callable[[Database, str], None]:
    """A stand-in for ``db.participation.record_consent`` that raises ``before`` or
    ``after`` writing the consent, once the session has been inserted."""
    record_consent = participation.record_consent

    def failing(database: Database, session_id: str) -> None:
        assert database.query("SELECT id FROM sessions WHERE id = ?", (session_id,))
        if when == "after":
            record_consent(database, session_id)
        raise ConsentFailed(f"consent write failed {when} the update")

    return failing
