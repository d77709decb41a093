"""The study learner: online learning, stored versions, and the validated background refit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.typing import NDArray

from app.services.learner import StudyLearner, model_factory
from db import Database, records
from models import LinearPreference, Prediction
from sim.behaviour import RANGE_HIGH, RANGE_LOW, Behaviour


@pytest.fixture
def database() -> Database:
    db = Database(":memory:")
    db.migrate()
    records.create_study(db, "st1", "study", {})
    return db


def _answers(n: int, seed: int = 0) -> list[tuple[NDArray[np.float64], Behaviour]]:
    """A smooth preference of six features: height rises with the first one."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = rng.uniform(-1, 1, size=6)
        y = (RANGE_LOW + RANGE_HIGH) / 2 + (RANGE_HIGH - RANGE_LOW) * 0.3 * np.tanh(x[:5])
        out.append((x, Behaviour.from_array(y)))
    return out


def test_prior_before_any_answer_asks_everywhere(database: Database) -> None:
    learner = StudyLearner(database, "st1", "plba", model_factory("linear"))
    estimate = learner.predict(np.zeros(6))
    assert np.allclose(estimate.var_norm, 1.0)


def test_answers_train_and_are_stored_as_versions(database: Database) -> None:
    learner = StudyLearner(database, "st1", "linear", model_factory("linear"), refit_every=0)
    errors = [learner.learn(x, b) for x, b in _answers(6)]
    assert errors[0] is None and all(e is not None for e in errors[2:])
    versions = database.query("SELECT kind, num_data, metrics FROM model_versions ORDER BY id")
    assert [v["kind"] for v in versions] == ["fit"] + ["update"] * 4
    assert json.loads(versions[-1]["metrics"])["condition"] == "linear"
    x, b = _answers(1, seed=9)[0]
    assert learner.predict(x).mean.height_m == pytest.approx(b.height_m, abs=15.0)


def test_background_refit_is_recorded_either_way(database: Database) -> None:
    learner = StudyLearner(database, "st1", "linear", model_factory("linear"), refit_every=5)
    for x, b in _answers(12):
        learner.learn(x, b)
        learner.wait_for_refit(60)
    refits = database.query("SELECT * FROM model_versions WHERE kind = 'refit'")
    rejected = database.query("SELECT * FROM events WHERE kind = 'model_refit_rejected'")
    assert refits or rejected
    for row in refits:
        metrics = json.loads(row["metrics"])
        assert metrics["refit_error"] <= metrics["online_error"]


class _Broken(LinearPreference):
    """A model whose predictions after fitting are NaN: a refit of it must be refused."""

    def predict(self, X: NDArray[np.float64]) -> Prediction:
        p = super().predict(X)
        return Prediction(mean=p.mean * np.nan, var_f=p.var_f, var_y=p.var_y)


def test_refit_that_predicts_nan_never_replaces_the_model(database: Database) -> None:
    made: list[LinearPreference] = []

    def factory() -> LinearPreference:
        # Sound until one model has been fitted (the online one); broken refits after.
        fitted = any(m.num_data > 0 for m in made)
        made.append(_Broken() if fitted else LinearPreference())
        return made[-1]

    learner = StudyLearner(database, "st1", "plba", factory, refit_every=4)
    for x, b in _answers(10):
        learner.learn(x, b)
        learner.wait_for_refit(60)
    assert any(isinstance(m, _Broken) for m in made), "a refit was attempted"
    assert database.query("SELECT * FROM model_versions WHERE kind = 'refit'") == []
    assert database.query("SELECT * FROM events WHERE kind = 'model_refit_rejected'")
    assert np.all(np.isfinite(learner.predict(np.zeros(6)).mean.to_array()))


def test_reload_after_withdrawal_forgets_the_old_model(database: Database) -> None:
    """With too few answers left to fit, the learner falls back to the prior, not to a
    model still holding a withdrawn participant's answers."""
    learner = StudyLearner(database, "st1", "plba", model_factory("linear"), refit_every=0)
    for x, b in _answers(4):
        learner.learn(x, b)
    assert not np.allclose(learner.predict(np.zeros(6)).var_norm, 1.0)
    learner.load()  # the database holds no feedback for this study: as after a withdrawal
    assert np.allclose(learner.predict(np.zeros(6)).var_norm, 1.0)
