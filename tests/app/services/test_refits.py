"""Full refits as Ray tasks (:class:`app.services.refits.RayFits`) on a local Ray of two
CPUs: the fit runs in a worker process, the model the front installs predicts what an
in-process fit of the same answers and seed predicts, population updates go on while
it runs, a refit overtaken by a withdrawal is dropped, and one that fails on the worker
leaves the old model serving.

Ray is imported inside the fixture only, so collecting this module (as the fast lane
does before it deselects it) loads no Ray.
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest

from app.services.learner import StudyLearner
from app.services.refits import (
    FitExecutor,
    FitJob,
    Fitted,
    PendingFit,
    PopulationKind,
    PopulationPreset,
    RayFits,
    fit_in_process,
)
from db import Database, records
from models import PreferenceGP
from sim.behaviour import DEFAULT, RANGE_HIGH, RANGE_LOW
from tests.app.services.test_learner import _answers, _place
from tests.conftest import wait_for

pytestmark = pytest.mark.slow

BOUNDS = np.c_[RANGE_LOW, RANGE_HIGH]
LEARN_AFTER = 6
REFIT_EVERY = 6
TOLERANCE = 1e-6
"""Largest difference (metres, m/s, formation code) allowed between the predictions of
a model refitted on a Ray worker and of one refitted in process. Both fit in float64
from the same seed with the same operations on the same torch threads
(:data:`app.services.refits.FIT_THREADS`, whatever this process runs on: on a worker's
one thread against this process's two, MKL's other blocking moved them 1.4e-4 apart),
and the checkpoint stores float64 parameters and rows exactly, so the two are equal;
the tolerance only allows for a BLAS that orders a reduction differently on another
machine, a millionth of a metre."""


def tiny_gp(kind: PopulationKind, seed: int) -> PreferenceGP:
    """A population GP that fits in a fraction of a second (16 inducing points)."""
    return PreferenceGP(seed=seed, iterations=40, num_inducing=16, output_bounds=BOUNDS)


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    """A local Ray of two CPUs for this module (``address="local"``: never a cluster
    another process started on this machine, which a bare ``ray.init()`` would join)."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


@pytest.fixture
def database() -> Iterator[Database]:
    db = Database(":memory:")
    db.migrate()
    records.create_study(db, "st1", "study", {})
    yield db
    db.close()


@dataclass
class Recording:
    """Wraps an executor and keeps every fit it made (replaces nothing); the fits from
    the ``hold_from``-th on (0: the population GP's first fit, 1: the first refit) are
    handed back only once the test sets ``release``."""

    inner: FitExecutor
    hold_from: int = 1
    fitted: list[Fitted] = field(default_factory=list)
    submitted: threading.Event = field(default_factory=threading.Event)
    release: threading.Event = field(default_factory=threading.Event)
    jobs: int = 0

    def __call__(self, job: FitJob) -> PendingFit:
        pending = self.inner(job)
        held = self.jobs >= self.hold_from
        self.jobs += 1
        if held:
            self.submitted.set()
        return _Recorded(self, pending, held)


@dataclass
class _Recorded:
    recording: Recording
    pending: PendingFit
    held: bool

    def done(self) -> bool:
        return (not self.held or self.recording.release.is_set()) and self.pending.done()

    def result(self) -> Fitted:
        if self.held:
            assert self.recording.release.wait(120), "the test never released the fit"
        fitted = self.pending.result()
        self.recording.fitted.append(fitted)
        return fitted


def released(inner: FitExecutor) -> Recording:
    recording = Recording(inner)
    recording.release.set()
    return recording


def learner(
    database: Database,
    executor: FitExecutor,
    *,
    background: bool = False,
    preset: PopulationPreset = tiny_gp,
) -> StudyLearner:
    return StudyLearner(
        database,
        "st1",
        "plba",
        background=background,
        learn_after_rows=LEARN_AFTER,
        refit_every=REFIT_EVERY,
        population=preset,
        fit_executor=executor,
    )


def teach(model: StudyLearner, answers: int, *, first: int = 0) -> None:
    """Sessions of two answers each, ended: their answers join the population."""
    for i, (x, b) in enumerate(_answers(first + answers, seed=3)[first:], start=first):
        model.learn(f"s{i // 2}", x, b)
        if i % 2:
            model.end_session(f"s{i // 2}")


def refits(database: Database) -> list[dict[str, object]]:
    return database.query("SELECT id, metrics FROM model_versions WHERE kind = 'refit'")


def events(database: Database, kind: str) -> list[dict[str, object]]:
    rows = database.query("SELECT payload FROM events WHERE kind = ?", (kind,))
    return [json.loads(str(r["payload"])) for r in rows]


def places() -> list[np.ndarray]:
    rng = np.random.default_rng(11)
    return [_place(s, rng) for s in ("park", "lake", "forest", "river", "city_block") * 4]


def test_a_refit_runs_on_a_worker_and_installs_what_an_in_process_fit_would(
    local_ray: None, database: Database
) -> None:
    on_ray = released(RayFits())
    remote = learner(database, on_ray)
    teach(remote, 24)
    other = Database(":memory:")
    other.migrate()
    records.create_study(other, "st1", "study", {})
    in_process = released(fit_in_process)
    local = learner(other, in_process)
    teach(local, 24)

    # 24 population answers: fitted at 6, refitted at 12, 18 and 24, on a worker each
    assert len(on_ray.fitted) == len(in_process.fitted) == 4
    assert all(f.pid != os.getpid() and f.node for f in on_ray.fitted)
    assert all(f.pid == os.getpid() for f in in_process.fitted)
    accepted = refits(database)
    assert len(accepted) == len(refits(other)) >= 1
    assert remote.version == accepted[-1]["id"]
    assert remote._model is not None and remote._model.learned is not None
    assert remote._model.learned.num_data == 24  # type: ignore[attr-defined]
    for x in places():
        here, there = local.predict("new", x), remote.predict("new", x)
        np.testing.assert_allclose(
            there.mean.to_array(), here.mean.to_array(), rtol=0, atol=TOLERANCE
        )
        np.testing.assert_allclose(there.uncertainty, here.uncertainty, rtol=0, atol=TOLERANCE)
    other.close()


def test_answers_taught_while_a_refit_runs_join_it(local_ray: None, database: Database) -> None:
    """The fit runs on the worker while sessions keep ending: their answers join the
    population at once (no end waits for the fit) and the refit learns them as updates
    before it is installed."""
    gated = Recording(RayFits())
    model = learner(database, gated, background=True)
    teach(model, 2 * REFIT_EVERY)
    assert gated.submitted.wait(60), "no refit was started"
    teach(model, 4, first=2 * REFIT_EVERY)
    wait_for(lambda: model.num_population == 2 * REFIT_EVERY + 4, 60, "the population update")
    assert refits(database) == []  # the refit is still held
    gated.release.set()
    model.wait(120)
    assert len(gated.fitted) == 2 and gated.fitted[1].pid != os.getpid()  # fit, refit
    [row] = refits(database)
    assert model.version == row["id"]
    assert model._model is not None and model._model.learned is not None
    assert model._model.learned.num_data == 2 * REFIT_EVERY + 4  # type: ignore[attr-defined]


def test_a_refit_overtaken_by_a_withdrawal_is_dropped(local_ray: None, database: Database) -> None:
    gated = Recording(RayFits())
    model = learner(database, gated, background=True)
    teach(model, 2 * REFIT_EVERY)
    assert gated.submitted.wait(60), "no refit was started"
    # a withdrawal reloads the learner from the stored answers (none here: back to the prior)
    model.load()
    gated.release.set()
    model.wait(120)
    assert len(gated.fitted) == 2, "the fit and the refit ran to the end on a worker"
    assert refits(database) == []
    assert events(database, "model_refit_failed") == []
    assert model.version is None
    for x in places()[:5]:
        np.testing.assert_allclose(
            model.predict("new", x).mean.to_array(), DEFAULT.to_array(), rtol=1e-6
        )


def refused_off(front: int, how: str) -> Callable[[PopulationKind, int], PreferenceGP]:
    """:func:`tiny_gp`, whose fit fails in any process but ``front``'s (a worker): it
    raises (``how="raise"``) or its process dies (``"exit"``)."""

    class Refused(PreferenceGP):
        def fit(self, X: object, Y: object, mask: object = None) -> None:
            if os.getpid() != front:
                if how == "exit":
                    os._exit(3)
                raise RuntimeError("this fit is refused on a worker")
            super().fit(X, Y, mask)  # type: ignore[arg-type]

    def preset(kind: PopulationKind, seed: int) -> PreferenceGP:
        return Refused(seed=seed, iterations=40, num_inducing=16, output_bounds=BOUNDS)

    return preset


@pytest.mark.parametrize(
    ("how", "error", "message"),
    [
        ("raise", "RuntimeError", "refused on a worker"),
        ("exit", "WorkerCrashedError", "worker"),
    ],
)
def test_a_refit_that_fails_on_the_worker_keeps_the_old_model(
    local_ray: None, database: Database, how: str, error: str, message: str
) -> None:
    on_ray = released(RayFits(max_retries=0))
    model = learner(database, on_ray, preset=refused_off(os.getpid(), how))
    teach(model, 2 * REFIT_EVERY - 2)  # fitted in the front at 6 answers
    fitted_version = model.version
    assert fitted_version is not None
    assert model._model is not None
    serving = model._model.learned
    before = [model.predict("new", x).mean.to_array() for x in places()[:5]]
    teach(model, 2, first=2 * REFIT_EVERY - 2)  # 12 answers: a refit, which fails there
    [failure] = events(database, "model_refit_failed")
    assert error in failure["error"]
    assert message in failure["message"]
    assert failure["condition"] == "plba"
    assert on_ray.fitted == [] and refits(database) == []
    assert model._model.learned is serving
    assert model.version == fitted_version
    # the old model still serves, and has learned the two newest answers as updates
    after = [model.predict("new", x).mean.to_array() for x in places()[:5]]
    assert all(np.all(np.isfinite(a)) for a in after)
    assert any(not np.allclose(a, b) for a, b in zip(after, before, strict=True))


def test_a_refit_no_node_can_run_times_out_and_the_next_may_start(
    local_ray: None, database: Database
) -> None:
    """A refit asking for a resource no node has would wait for good; it is cancelled
    after its timeout, recorded, and the learner may refit again."""
    nowhere = released(RayFits(resources={"nowhere": 1.0}, timeout_s=2.0))
    model = learner(database, nowhere)
    teach(model, 2 * REFIT_EVERY)
    [failure] = events(database, "model_refit_failed")
    assert "GetTimeoutError" in failure["error"]
    assert nowhere.fitted == [] and refits(database) == []
    assert not model._refitting
    model.fit_executor = released(RayFits())
    teach(model, REFIT_EVERY, first=2 * REFIT_EVERY)
    assert len(refits(database)) == 1
