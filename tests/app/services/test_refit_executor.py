"""The learner's fit executor without Ray: the in-process default, a refit whose fit
fails (recorded, the old model kept), the learners handing their executor to every
learner, clear errors for bad arguments, and that nothing here or in the Ray tests'
modules loads Ray when imported (the fast lane collects them all)."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from app.schemas import StudyConfig
from app.services.learner import StudyLearner, input_weights
from app.services.learners import Learners
from app.services.refits import FIT_THREADS, FitJob, PendingFit, RayFits, fit, fit_in_process
from db import Database, records
from models import LinearPreference, PreferenceGP
from sim.behaviour import RANGE_HIGH, RANGE_LOW
from sim.descriptors import TYPICAL_OF
from tests.app.services.test_learner import _answers
from tests.app.services.test_refits import Recording, tiny_gp

pytestmark = pytest.mark.fast

ROOT = Path(__file__).resolve().parents[3]
BOUNDS = np.c_[RANGE_LOW, RANGE_HIGH]


@pytest.fixture
def database(tmp_path: Path) -> Database:
    db = Database(tmp_path / "plba.sqlite")
    db.migrate()
    records.create_study(db, "st1", "study", {"conditions": ["linear"]})
    return db


def taught(database: Database, **options: Any) -> StudyLearner:
    """A linear learner fitted at 4 population answers and due a refit at 8, taught 8
    answers of one-answer sessions."""
    model = StudyLearner(
        database, "st1", "linear", background=False, learn_after_rows=4, refit_every=4, **options
    )
    for i, (x, b) in enumerate(_answers(8)):
        model.learn(f"s{i}", x, b)
        model.end_session(f"s{i}")
    return model


class _Refused(LinearPreference):
    def fit(self, X: object, Y: object, mask: object = None) -> None:
        raise RuntimeError("this fit is refused")


def test_a_fit_is_the_same_model_whatever_threads_its_process_runs_on() -> None:
    """The regression of a Ray refit that predicted 1.4e-4 away from the same fit in
    process: the worker ran on one torch thread, the process on two. A fit runs on
    :data:`FIT_THREADS` wherever it runs, and hands the process its own count back."""
    answers = _answers(12, seed=3)
    X = np.array([x for x, _ in answers])
    Y = np.array([b.to_array() for _, b in answers])
    job = FitJob("plba", 0, X, Y, tiny_gp, PreferenceGP.load)
    before = torch.get_num_threads()
    means = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            model, _ = fit(job)
            assert torch.get_num_threads() == threads
            assert isinstance(model, PreferenceGP)
            means.append(model.predict(X).mean)
    finally:
        torch.set_num_threads(before)
    assert FIT_THREADS == 1
    np.testing.assert_array_equal(means[0], means[1])


def test_a_failed_refit_is_recorded_and_the_old_model_serves(database: Database) -> None:
    made: list[LinearPreference] = []

    def preset(kind: str, seed: int) -> LinearPreference:
        # the first fit (in the front, at 4 answers) works; every refit's fails
        made.append((_Refused if made else LinearPreference)(output_bounds=BOUNDS))
        return made[-1]

    model = taught(database, population=preset)
    assert model.fit_executor is fit_in_process
    assert len(made) == 2 and isinstance(made[1], _Refused), "one refit was attempted"
    assert model._model is not None and model._model.learned is made[0]
    rows = database.query("SELECT payload FROM events WHERE kind = 'model_refit_failed'")
    assert len(rows) == 1
    assert '"error": "RuntimeError"' in rows[0]["payload"]
    assert "this fit is refused" in rows[0]["payload"]
    assert database.query("SELECT id FROM model_versions WHERE kind = 'refit'") == []


def test_an_executor_that_cannot_start_a_refit_keeps_the_model(database: Database) -> None:
    def unavailable(job: FitJob) -> PendingFit:
        raise RuntimeError("no cluster")

    model = taught(database, fit_executor=unavailable)
    rows = database.query("SELECT payload FROM events WHERE kind = 'model_refit_failed'")
    assert len(rows) == 1 and "no cluster" in rows[0]["payload"]
    assert model.num_population == 8
    assert not model._refitting  # the next due refit may start


def test_a_refit_learns_the_inputs_the_population_model_is_queried_at(
    database: Database,
) -> None:
    """The hierarchy fits, queries and updates its population model on the descriptors
    as deviations from their typical values, scaled by the input weights; a refit
    fitted on the raw descriptors (as refits once were) would be queried at a quarter
    of the place descriptors' spread it learned."""
    jobs: list[FitJob] = []

    def recording(job: FitJob) -> PendingFit:
        jobs.append(job)
        return fit_in_process(job)

    model = taught(database, fit_executor=recording)
    first, refit = jobs  # the first fit on 4 answers, the refit on 8 less 2 held out
    assert (len(first.X), len(refit.X)) == (4, 6)
    raw = np.stack([x for x, _ in _answers(8)])
    assert model._model is not None
    seen = raw.copy()  # each place descriptor as its deviation from its typical value
    for place, typical in TYPICAL_OF:
        seen[:, place] -= raw[:, typical]
    for job in jobs:
        np.testing.assert_allclose(job.X, seen[: len(job.X)] * input_weights())
        np.testing.assert_allclose(job.X, model._model.population_inputs(raw[: len(job.X)]))


def test_the_first_fit_runs_off_the_learners_lock(database: Database) -> None:
    """The population model's first fit (at ``learn_after_rows``) goes through the fit
    executor outside the learner's lock: while it is held, a session still gets its
    predictions and teaches its answers; then the fitted model is adopted as it is."""
    held = Recording(fit_in_process, hold_from=0)
    model = StudyLearner(
        database, "st1", "linear", learn_after_rows=4, refit_every=0, fit_executor=held
    )
    answers = _answers(5)
    for i, (x, b) in enumerate(answers[:4]):
        model.learn(f"s{i}", x, b)
        model.end_session(f"s{i}")
    assert held.submitted.wait(30), "the first fit went elsewhere than the executor"
    served = threading.Event()

    def session() -> None:
        x, b = answers[4]
        model.predict("s4", x)
        model.learn("s4", x, b)
        served.set()

    threading.Thread(target=session, daemon=True).start()
    assert served.wait(30), "a session waited for the first fit"
    assert model._model is not None and model._model.learned is None
    held.release.set()
    model.wait(60)
    [fitted] = held.fitted
    assert model._model.learned is fitted.model
    assert model.num_population == 4
    assert database.query("SELECT id FROM model_versions WHERE kind = 'fit'")


def test_the_learners_hand_their_executor_to_every_learner(database: Database) -> None:
    def executor(job: FitJob) -> PendingFit:
        return fit_in_process(job)

    def make(db: Database, study_id: str, condition: str, config: StudyConfig) -> StudyLearner:
        return StudyLearner(db, study_id, condition, background=False)

    assert Learners(database, make).get("st1", "linear").fit_executor is fit_in_process
    learner = Learners(database, make, fit_executor=executor).get("st1", "linear")
    assert learner.fit_executor is executor


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        ({"num_cpus": 0}, "num_cpus"),
        ({"max_retries": -1}, "max_retries"),
        ({"resources": {"second": 0}}, "resources"),
        ({"timeout_s": 0}, "timeout_s"),
    ],
)
def test_bad_ray_fit_arguments_are_named(arguments: dict[str, object], named: str) -> None:
    with pytest.raises(ValueError, match=named):
        RayFits(**arguments)  # type: ignore[arg-type]


def test_a_fit_job_names_mismatched_rows() -> None:
    with pytest.raises(ValueError, match="X and Y"):
        FitJob(
            kind="linear",
            seed=0,
            X=np.zeros((3, 4)),
            Y=np.zeros((2, 5)),
            preset=lambda kind, seed: LinearPreference(),
            loader=LinearPreference.load,
        )


def test_importing_the_refit_modules_and_their_tests_loads_no_ray() -> None:
    """Ray loads only when a RayFits submits (or a slow test's fixture starts it)."""
    modules = (
        "app.services.learners",
        "app.services.refits",
        "tests.ray_cluster",
        "tests.app.services.test_refits",
        "tests.app.services.test_refits_cluster",
    )
    code = f"import sys\nfor m in {modules!r}: __import__(m)\nprint('ray' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
