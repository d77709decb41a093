"""The study learner: a sane prior, per-participant effects, last_answer, stored
versions and the validated background refit."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
from numpy.typing import NDArray

import app.services.learner as learner_module
from app.services.learner import StudyLearner
from db import Database, records
from models import LinearPreference
from sim.behaviour import DEFAULT, RANGE_HIGH, RANGE_LOW, Behaviour
from sim.descriptors import DESCRIPTOR_NAMES
from sim.site import SCENE_TYPES

pytestmark = pytest.mark.fast

D = len(DESCRIPTOR_NAMES)


@pytest.fixture
def database() -> Database:
    db = Database(":memory:")
    db.migrate()
    records.create_study(db, "st1", "study", {})
    return db


def _place(scene: str, rng: np.random.Generator) -> NDArray[np.float64]:
    """Standardised descriptors of a place in ``scene`` (its indicator set)."""
    x = 0.3 * rng.standard_normal(D)
    first = DESCRIPTOR_NAMES.index(f"scene_{SCENE_TYPES[0]}")
    x[first : first + len(SCENE_TYPES)] = -0.38
    x[DESCRIPTOR_NAMES.index(f"scene_{scene}")] = 2.65
    return x


def _answers(n: int, seed: int = 0) -> list[tuple[NDArray[np.float64], Behaviour]]:
    """A smooth preference: every behaviour rises with the first descriptor."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        x = _place(SCENE_TYPES[i % len(SCENE_TYPES)], rng)
        y = (RANGE_LOW + RANGE_HIGH) / 2 + (RANGE_HIGH - RANGE_LOW) * 0.3 * np.tanh(x[:5])
        out.append((x, Behaviour.from_array(y)))
    return out


@pytest.mark.parametrize("condition", ["plba", "linear", "fixed", "last_answer"])
def test_zero_data_prediction_is_default(database: Database, condition: str) -> None:
    learner = StudyLearner(database, "st1", condition)
    estimate = learner.predict("s1", _place("park", np.random.default_rng(0)))
    np.testing.assert_allclose(estimate.mean.to_array(), DEFAULT.to_array(), rtol=1e-6)
    assert np.all(estimate.uncertainty > 0.6)


def test_unknown_condition_names_the_argument(database: Database) -> None:
    with pytest.raises(ValueError, match="condition"):
        StudyLearner(database, "st1", "bandit")


def test_two_close_answers_fix_no_scale(database: Database) -> None:
    """The cold-start bug: two answers at nearly the same place used to set the feature
    scale for good, so a later place read |x| ~ 775. Inputs are standardised by the
    site, so a far place gets a sane, prior-like prediction."""
    learner = StudyLearner(database, "st1", "plba", background=False)
    x = _place("park", np.random.default_rng(1))
    for k in range(2):
        learner.learn(f"s{k}", x + 0.005 * k, Behaviour(20.0, 60.0, 10.0, 12.0, 0.9))
        learner.end_session(f"s{k}")
    far = _place("forest", np.random.default_rng(2)) * 3.0
    estimate = learner.predict("new", far)
    assert np.all(np.isfinite(estimate.mean.to_array()))
    assert abs(estimate.mean.height_m - DEFAULT.height_m) < 15.0


def test_a_participant_effect_moves_one_person_and_not_another(database: Database) -> None:
    learner = StudyLearner(database, "st1", "plba", background=False)
    rng = np.random.default_rng(3)
    likes_high = Behaviour(20.0, 60.0, 10.0, 12.0, 0.9)
    for _ in range(3):
        learner.learn("alice", _place("park", rng), likes_high)
    here = _place("park", rng)
    alice, bob = learner.predict("alice", here), learner.predict("bob", here)
    assert np.allclose(bob.mean.to_array(), DEFAULT.to_array())
    assert alice.mean.height_m > DEFAULT.height_m + 15.0
    assert np.all(alice.uncertainty < bob.uncertainty)
    assert learner.end_session("alice") == 3
    # Bob now starts from the population, which learned Alice's answers
    assert learner.predict("bob", here).mean.height_m > DEFAULT.height_m


def test_last_answer_flies_the_latest_answer_of_the_scene(database: Database) -> None:
    learner = StudyLearner(database, "st1", "last_answer")
    rng = np.random.default_rng(4)
    first, second = Behaviour(3.0, 10.0, 1.0, 2.0, 0.0), Behaviour(9.0, 40.0, 6.0, 7.0, 1.0)
    learner.learn("s1", _place("park", rng), first)
    learner.learn("s1", _place("park", rng), second)
    assert learner.predict("s1", _place("park", rng)).mean == second
    assert learner.predict("s1", _place("lake", rng)).mean == DEFAULT
    assert learner.predict("s2", _place("park", rng)).mean == DEFAULT
    assert np.all(learner.predict("s1", _place("park", rng)).uncertainty == 0.0)


def test_fixed_ignores_answers(database: Database) -> None:
    learner = StudyLearner(database, "st1", "fixed")
    x = _place("park", np.random.default_rng(5))
    learner.learn("s1", x, Behaviour(3.0, 10.0, 1.0, 2.0, 0.0))
    assert learner.predict("s1", x).mean == DEFAULT


def test_yoked_conditions_ask_on_a_plba_schedule(database: Database) -> None:
    """A yoked fixed condition reads the uncertainty of a plba model of its answers."""
    yoked = StudyLearner(database, "st1", "fixed", yoked=True, background=False)
    plba = StudyLearner(database, "st1", "plba", background=False)
    rng = np.random.default_rng(6)
    for _ in range(3):
        x, b = _place("park", rng), Behaviour(20.0, 60.0, 10.0, 12.0, 0.9)
        yoked.learn("s1", x, b)
        plba.learn("s1", x, b)
    here = _place("park", rng)
    np.testing.assert_allclose(
        yoked.predict("s1", here).uncertainty, plba.predict("s1", here).uncertainty
    )
    assert yoked.predict("s1", here).mean == DEFAULT


def test_answers_are_versions_without_parameters_until_fitted(database: Database) -> None:
    learner = StudyLearner(
        database, "st1", "linear", refit_every=0, background=False, learn_after_rows=6
    )
    for i, (x, b) in enumerate(_answers(8)):
        learner.learn(f"s{i // 2}", x, b)
        if i % 2:
            learner.end_session(f"s{i // 2}")
    versions = database.query(
        "SELECT kind, params IS NOT NULL AS has_params, metrics FROM model_versions ORDER BY id"
    )
    kinds = [(v["kind"], v["has_params"]) for v in versions]
    assert kinds.count(("update", 0)) == 8
    assert ("fit", 1) in kinds
    assert json.loads(versions[-1]["metrics"])["condition"] == "linear"


def test_background_refit_is_validated(database: Database) -> None:
    learner = StudyLearner(
        database, "st1", "linear", refit_every=4, background=True, learn_after_rows=6
    )
    for i, (x, b) in enumerate(_answers(20)):
        learner.learn(f"s{i}", x, b)
        learner.end_session(f"s{i}")
        learner.wait(60)
    refits = database.query("SELECT * FROM model_versions WHERE kind = 'refit'")
    rejected = database.query("SELECT * FROM events WHERE kind = 'model_refit_rejected'")
    assert refits or rejected
    for row in refits:
        metrics = json.loads(row["metrics"])
        assert metrics["refit_error"] <= metrics["online_error"]


class _Broken(LinearPreference):
    """A refit whose predictions are NaN: it must be refused."""

    def predict_link(self, X: object) -> tuple[NDArray[np.float64], ...]:  # type: ignore[override]
        mean, var_f, var_y = super().predict_link(X)  # type: ignore[arg-type]
        return mean * np.nan, var_f, var_y


def test_refit_that_predicts_nan_never_replaces_the_model(
    database: Database, monkeypatch: pytest.MonkeyPatch
) -> None:
    made: list[LinearPreference] = []

    def learned(kind: str, seed: int = 0) -> LinearPreference:
        made.append(
            _Broken(output_bounds=np.c_[RANGE_LOW, RANGE_HIGH])
            if made
            else LinearPreference(output_bounds=np.c_[RANGE_LOW, RANGE_HIGH])
        )
        return made[-1]

    monkeypatch.setattr(learner_module, "learned_population", learned)
    learner = StudyLearner(
        database, "st1", "linear", refit_every=3, background=False, learn_after_rows=4
    )
    for i, (x, b) in enumerate(_answers(12)):
        learner.learn(f"s{i}", x, b)
        learner.end_session(f"s{i}")
    assert any(isinstance(m, _Broken) for m in made), "a refit was attempted"
    assert database.query("SELECT * FROM model_versions WHERE kind = 'refit'") == []
    assert database.query("SELECT * FROM events WHERE kind = 'model_refit_rejected'")
    x = _answers(1, seed=9)[0][0]
    assert np.all(np.isfinite(learner.predict("new", x).mean.to_array()))


def test_reload_after_withdrawal_forgets_the_old_model(database: Database) -> None:
    """With no stored answers left, the learner is back at the prior."""
    learner = StudyLearner(database, "st1", "plba", refit_every=0, background=False)
    for i, (x, b) in enumerate(_answers(4)):
        learner.learn(f"s{i}", x, b)
        learner.end_session(f"s{i}")
    x = _answers(1, seed=9)[0][0]
    assert not np.allclose(learner.predict("new", x).mean.to_array(), DEFAULT.to_array())
    learner.load()  # the database holds no feedback for this study: as after a withdrawal
    np.testing.assert_allclose(learner.predict("new", x).mean.to_array(), DEFAULT.to_array())


def test_reload_keeps_an_unyoked_condition_on_its_own_uncertainty(database: Database) -> None:
    """A linear condition that is not yoked reads its own model's uncertainty, also
    after a reload (which once built a plba schedule model for every condition)."""
    learner = StudyLearner(database, "st1", "linear", background=False)
    learner.load()
    x = _place("park", np.random.default_rng(7))
    assert learner._schedule is learner._model
    fixed = StudyLearner(database, "st1", "fixed", background=False)
    fixed.load()
    assert np.all(fixed.predict("s1", x).uncertainty == 1.0)


def test_sessions_ending_at_once_all_join_the_population(database: Database) -> None:
    """Sessions of one condition end at the same moment (a study's last minute): every
    end chains its population update after the previous one, none fails joining a
    background thread that has not started yet, and every answer is taught once."""
    learner = StudyLearner(database, "st1", "fixed")  # background work, no GP fit
    sessions = [f"s{k}" for k in range(12)]
    for k, (x, y) in enumerate(_answers(len(sessions), seed=7)):
        learner.learn(sessions[k], x, y)
    barrier = threading.Barrier(len(sessions))
    errors: list[BaseException] = []

    def end(session_id: str) -> None:
        barrier.wait()
        try:
            learner.end_session(session_id)
            learner.wait()
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=end, args=(s,)) for s in sessions]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60.0)
    learner.wait()
    assert errors == []
    assert learner.num_population == len(sessions)
