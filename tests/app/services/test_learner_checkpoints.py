"""Checkpoints of the study learner: written when the population model is fitted or
refitted, never under the learner's lock; a restart restores the newest one whose
answers are all still stored instead of fitting again, and falls back to a fit when
none is usable; :attr:`StudyLearner.version` names the checkpoint that serves."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest

import app.services.learner as learner_module
from app.services import checkpoints
from app.services.learner import StudyLearner
from db import Database, participation, records
from db import live_loop as store
from models import LinearPreference, PreferenceGP
from sim.behaviour import Behaviour
from tests.app.services.test_learner import _answers, _place

pytestmark = pytest.mark.slow

LEARN_AFTER = 6
ANSWERS_PER_SESSION = 2


@pytest.fixture(autouse=True)
def quick_fits(monkeypatch: pytest.MonkeyPatch) -> None:
    """The console's population GP with fewer optimiser steps (what is tested here is
    storing and restoring it, not its fit)."""
    make = learner_module.learned_population

    def quick(kind: Literal["plba", "linear"], seed: int = 0) -> checkpoints.SavedModel:
        model = make(kind, seed)
        if isinstance(model, PreferenceGP):
            model.config["iterations"] = 40
        return model

    monkeypatch.setattr(learner_module, "learned_population", quick)


@pytest.fixture
def database(tmp_path: Path) -> Database:
    db = Database(tmp_path / "plba.sqlite")
    db.migrate()
    records.create_study(db, "st1", "study", {})
    return db


def _learner(database: Database, condition: str, **kwargs: Any) -> StudyLearner:
    options: dict[str, Any] = {
        "refit_every": 0,
        "background": False,
        "learn_after_rows": LEARN_AFTER,
        **kwargs,
    }
    return StudyLearner(database, "st1", condition, **options)


def _answered(
    database: Database, learner: StudyLearner, session: str, answers: list[tuple[Any, Behaviour]]
) -> None:
    """Store ``answers`` as ``session``'s feedback (a running session of the learner's
    condition, created if new) and teach them to the learner, as a mission does."""
    if not database.query("SELECT id FROM sessions WHERE id = ?", (session,)):
        records.create_session(
            database,
            session_id=session,
            participant_id=f"p-{session}",
            study_id="st1",
            participant_label=None,
            condition=learner.condition,
            seed=1,
            token_hash=f"hash-{session}",
        )
        records.set_session_state(database, session, "running")
    for x, preferred in answers:
        query_id = f"q{len(database.query('SELECT id FROM queries'))}"
        store.open_query(
            database,
            query_id=query_id,
            session_id=session,
            study_id="st1",
            decision_idx=0,
            sim_time_s=1.0,
            scene="park",
            descriptors=x.tolist(),
            features=[0.0],
            current=preferred.as_tuple(),
            predicted=preferred.as_tuple(),
            variance=(1, 1, 1, 1, 1),
            deadline_at="2099-01-01T00:00:00+00:00",
        )
        store.answer_query(
            database,
            session_id=session,
            query_id=query_id,
            ratings={"quality": 5, "progress": 5, "safety": 5},
            preferred=preferred.as_tuple(),
            source="rest",
            response_time_s=1.0,
        )
        learner.learn(session, x, preferred)


def _run_sessions(
    database: Database, learner: StudyLearner, ended: int, *, running: int = 1, first: int = 0
) -> None:
    """Sessions ``first`` … ``ended - 1`` of two answers each that end, then one answer
    of a session that keeps running (``running``: 0 for none)."""
    answers = _answers(ANSWERS_PER_SESSION * ended + running)
    for k in range(first, ended):
        session = f"s{k}"
        _answered(database, learner, session, answers[2 * k : 2 * k + 2])
        records.set_session_state(database, session, "mission_complete")
        learner.end_session(session)
    if running:
        _answered(database, learner, "live", answers[ANSWERS_PER_SESSION * ended :])
    learner.wait(120)


def _checkpoints(database: Database) -> list[dict[str, Any]]:
    return database.query(
        "SELECT id, kind, condition, population_rows, num_data FROM model_versions "
        "WHERE params IS NOT NULL ORDER BY id"
    )


@pytest.fixture
def fits(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The population model fits made (each still trains: the counter wraps it)."""
    made: list[str] = []
    for cls in (PreferenceGP, LinearPreference):
        original: Callable[..., None] = cls.fit

        def counted(self: Any, *args: Any, _fit: Callable[..., None] = original) -> None:
            made.append(type(self).__name__)
            _fit(self, *args)

        monkeypatch.setattr(cls, "fit", counted)
    return made


def _probe(learner: StudyLearner, sessions: tuple[str, ...] = ("new", "live")) -> np.ndarray:
    rng = np.random.default_rng(11)
    places = [_place(scene, rng) for scene in ("park", "forest", "lake")]
    return np.array(
        [
            np.r_[est.mean.to_array(), est.var_f, est.uncertainty]
            for session in sessions
            for est in (learner.predict(session, x) for x in places)
        ]
    )


@pytest.mark.parametrize(("condition", "yoked"), [("plba", False), ("linear", True)])
def test_a_checkpoint_is_written_at_the_fit_not_at_every_answer(
    database: Database, condition: str, yoked: bool
) -> None:
    learner = _learner(database, condition, yoked=yoked)
    _run_sessions(database, learner, ended=4)
    (checkpoint,) = _checkpoints(database)
    assert checkpoint["kind"] == "fit"
    assert checkpoint["condition"] == condition
    assert checkpoint["population_rows"] == LEARN_AFTER
    assert learner.version == checkpoint["id"]
    updates = database.query("SELECT params FROM model_versions WHERE kind = 'update'")
    assert len(updates) == 4 * ANSWERS_PER_SESSION + 1
    assert all(u["params"] is None for u in updates)


def test_no_database_write_and_no_serialisation_under_the_learner_lock(
    database: Database, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The mission thread answers and the population thread fits: neither writes to
    the database or serialises a model while holding the learner's lock (a mission's
    predictions wait on that lock)."""
    learner = _learner(database, "plba", background=True)
    held: list[str] = []
    saved_on: list[str] = []

    def lock_held() -> bool:
        """Whether the calling thread holds the learner's (re-entrant) lock."""
        return bool(learner._lock._is_owned())  # type: ignore[attr-defined]

    transaction = database.transaction

    @contextmanager
    def watched(**kwargs: Any) -> Iterator[Any]:
        if lock_held():
            held.append(f"database write on {threading.current_thread().name}")
        with transaction(**kwargs) as tx:
            yield tx

    save = PreferenceGP.save

    def watched_save(self: PreferenceGP, path: Path | str) -> None:
        saved_on.append(threading.current_thread().name)
        if lock_held():
            held.append("serialisation")
        save(self, path)

    monkeypatch.setattr(database, "transaction", watched)
    monkeypatch.setattr(PreferenceGP, "save", watched_save)
    _run_sessions(database, learner, ended=4)
    assert held == []
    assert saved_on and threading.current_thread().name not in saved_on
    assert len(_checkpoints(database)) == 1


@pytest.mark.parametrize(("condition", "yoked"), [("plba", False), ("fixed", True)])
def test_a_restart_restores_the_checkpoint_without_fitting(
    database: Database, fits: list[str], condition: str, yoked: bool
) -> None:
    first = _learner(database, condition, yoked=yoked)
    _run_sessions(database, first, ended=4)  # fitted at 6 answers, 2 more as updates
    assert fits == ["PreferenceGP"]
    before = _probe(first)

    restarted = _learner(database, condition, yoked=yoked)
    restarted.load()
    assert fits == ["PreferenceGP"], "the restart fitted again"
    assert restarted.version == first.version == _checkpoints(database)[0]["id"]
    assert restarted.num_population == first.num_population == 4 * ANSWERS_PER_SESSION
    np.testing.assert_allclose(_probe(restarted), before, rtol=1e-6, atol=1e-9)
    loaded = database.query("SELECT payload FROM events WHERE kind = 'model_checkpoint_loaded'")
    assert len(loaded) == 1
    assert len(_checkpoints(database)) == 1, "a restored model is not stored again"


@pytest.mark.parametrize("damage", ["garbage", "truncated", "foreign_zip"])
def test_an_unreadable_checkpoint_is_an_event_and_the_restart_fits(
    database: Database, fits: list[str], damage: str
) -> None:
    first = _learner(database, "plba")
    _run_sessions(database, first, ended=4)
    (checkpoint,) = _checkpoints(database)
    blob = store.model_params(database, checkpoint["id"])
    assert blob is not None
    broken = {
        "garbage": b"\x00\xffnot a checkpoint",
        "truncated": blob[: len(blob) // 2],
        "foreign_zip": blob.replace(b"rows.npy", b"rows.xyz"),
    }[damage]
    with database.transaction() as tx:
        tx.execute("UPDATE model_versions SET params = ? WHERE id = ?", (broken, checkpoint["id"]))
    restarted = _learner(database, "plba")
    restarted.load()
    assert fits == ["PreferenceGP", "PreferenceGP"]
    events = database.query("SELECT payload FROM events WHERE kind = 'model_checkpoint_invalid'")
    assert len(events) == 1 and f'"model_version": {checkpoint["id"]}' in events[0]["payload"]
    refitted = _checkpoints(database)[-1]
    assert refitted["id"] != checkpoint["id"] and refitted["population_rows"] == 8
    assert restarted.version == refitted["id"]
    assert np.all(np.isfinite(_probe(restarted)))


def test_a_checkpoint_that_learned_withdrawn_answers_is_not_restored(
    database: Database, fits: list[str]
) -> None:
    """Even when its parameters survive (an old copy put back), a checkpoint holding
    an answer that is no longer stored is stale: the restart fits on what is left."""
    first = _learner(database, "plba")
    _run_sessions(database, first, ended=4, running=0)
    (checkpoint,) = _checkpoints(database)
    blob = store.model_params(database, checkpoint["id"])
    participation.withdraw_participant(database, "p-s0")
    with database.transaction() as tx:
        tx.execute("UPDATE model_versions SET params = ? WHERE id = ?", (blob, checkpoint["id"]))
    restarted = _learner(database, "plba")
    restarted.load()
    assert fits == ["PreferenceGP", "PreferenceGP"]
    assert restarted.num_population == 3 * ANSWERS_PER_SESSION
    assert restarted.version == _checkpoints(database)[-1]["id"] != checkpoint["id"]
    assert not database.query("SELECT id FROM events WHERE kind = 'model_checkpoint_invalid'")


def test_no_checkpoint_is_stored_after_a_withdrawal_the_learner_has_not_reloaded(
    database: Database,
) -> None:
    """A withdrawal between reading the answers and storing the model: the model may
    hold the withdrawn answers, so its parameters are not stored."""
    learner = _learner(database, "plba")
    learner.load()
    _run_sessions(database, learner, ended=2, running=0)
    records.create_session(
        database,
        session_id="gone",
        participant_id="p-gone",
        study_id="st1",
        participant_label=None,
        condition="plba",
        seed=1,
        token_hash="hash-gone",
    )
    participation.withdraw_participant(database, "p-gone")
    _run_sessions(database, learner, ended=4, running=0, first=2)
    assert learner._model is not None and learner._model.learns_hyperparameters
    assert _checkpoints(database) == []
    assert learner.version is None


def test_an_accepted_refit_is_the_serving_version(database: Database) -> None:
    learner = _learner(database, "linear", refit_every=2, background=True)
    _run_sessions(database, learner, ended=6, running=0)
    refits = [c for c in _checkpoints(database) if c["kind"] == "refit"]
    rejected = database.query("SELECT id FROM events WHERE kind = 'model_refit_rejected'")
    assert refits or rejected
    latest = _checkpoints(database)[-1]
    assert learner.version == latest["id"]
