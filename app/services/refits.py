"""Where a study learner's full fits run: in the front's own thread, or as Ray tasks.

A *refit* fits a fresh population model (:data:`app.services.learner.REFIT_EVERY`
population answers after the last) on every population answer but the most recent
held out: a fraction of a second for ridge, seconds for the console's GP (about 3 s on
80 answers on one core here), more as the population grows. The population model's
*first fit* (at :data:`app.services.learner.LEARN_AFTER_ROWS` answers, when a session's
end brings them) goes the same way, on every population answer. The learner hands a
:class:`FitJob` (the training rows and the model preset's construction arguments) to
its *fit executor* and gets a :class:`PendingFit` back, whose :meth:`PendingFit.result`
is the :class:`Fitted` model. Everything else stays in the front: validating a refit
on the held-out answers, teaching it the answers that arrived meanwhile, installing it
only if no newer answers or withdrawal overtook it (a first fit: only if the population
is still the one it was fitted on), and writing the checkpoint (the front is the only
database writer). A fit in :meth:`~app.services.learner.StudyLearner.load` (a restart
without a usable checkpoint, a reload after a withdrawal) still runs in the front, under
the learner's lock.

Executors:

* :func:`fit_in_process` (the default): the fit runs in the calling thread, the
  learner's background thread, as it always did; the tests' default.
* :class:`RayFits`: the fit runs as a Ray task on a worker of the cluster the process
  joined (``ray.init`` is the caller's business: the console's startup, a test). The
  task builds the model from the preset, fits it and returns it serialised as a
  checkpoint serialises it (:func:`app.services.checkpoints.to_bytes`: the model's own
  ``save`` plus the keys of the rows it learned); the front reads it back with the
  job's loader and checks that it learned exactly the rows it was sent. So a refit
  never holds the front's GIL, and a mission or a request never waits for one. Hand it
  to the learners: ``Learners(database, make, fit_executor=RayFits())``.

Nothing here imports Ray at import time: Ray is imported when a :class:`RayFits`
submits its first job, so the in-process console and the fast tests never load it.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, Literal, Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from app.services import checkpoints
from app.services.checkpoints import Loader, SavedModel, row_key

Array = NDArray[np.float64]
PopulationKind = Literal["plba", "linear"]
PopulationPreset = Callable[[PopulationKind, int], SavedModel]
"""Builds a condition's population model that learns its hyperparameters, from the
condition's kind and a seed (:func:`app.services.learner.learned_population` in the
console; a test hands a tiny one). A Ray task receives it pickled: a module-level
function goes by reference (its module must import on the worker), a closure by value."""

MODEL_MEMBER = "model"
"""The checkpoint member a refit's model travels in."""


@dataclass(frozen=True)
class FitJob:
    """One fit (a refit or a first fit): fit ``preset(kind, seed)`` on ``X (n, D)``,
    ``Y (n, 5)``.

    Attributes:
        kind: the condition's population kind.
        seed: seeds the model.
        X: the training rows' inputs: their place descriptors as the population model
            sees them (:meth:`models.hierarchy.HierarchicalPreference.population_inputs`).
        Y: the training rows' answered behaviours.
        preset: builds the model (see :data:`PopulationPreset`).
        loader: reads back what the model's ``save`` wrote (``PreferenceGP.load`` …);
            used in the front only.
    """

    kind: PopulationKind
    seed: int
    X: Array
    Y: Array
    preset: PopulationPreset
    loader: Loader

    def __post_init__(self) -> None:
        if self.X.ndim != 2 or self.Y.ndim != 2 or self.X.shape[0] != self.Y.shape[0]:
            raise ValueError(
                f"X and Y must be (n, D) and (n, 5) with the same n, got {self.X.shape} "
                f"and {self.Y.shape}"
            )

    def keys(self) -> list[int]:
        """The :func:`~app.services.checkpoints.row_key` of each training row."""
        return [row_key(x, y) for x, y in zip(self.X, self.Y, strict=True)]


@dataclass(frozen=True)
class Fitted:
    """A refit's model and where it was fitted.

    Attributes:
        model: the fitted population model (read back in the front, for Ray).
        pid: the process that fitted it.
        node: the Ray node id it was fitted on (``""`` in process).
        fit_s: wall seconds of the fit itself (building and ``fit``).
    """

    model: SavedModel
    pid: int
    node: str
    fit_s: float


class PendingFit(Protocol):
    """A refit submitted to an executor."""

    def done(self) -> bool:
        """Whether :meth:`result` returns without waiting."""
        ...

    def result(self) -> Fitted:
        """The fitted model (waits for it); raises what the fit raised."""
        ...


FitExecutor = Callable[[FitJob], PendingFit]
"""Starts a refit: :func:`fit_in_process` or a :class:`RayFits`."""


FIT_THREADS = 1
"""Torch intra-op threads every fit runs on, in whichever process runs it. A fit depends
on them: MKL blocks a product or a factorisation differently on one thread than on two,
and the optimiser carries that last-bit difference on (the test population's 40-step fit
moved predictions by 2.5e-2 between one and two threads, and not at all between two runs
on the same count). Pinning them makes a refit on a Ray worker (where Ray sets one thread
a reserved CPU) and one in process (on whatever the process was set to) the same model."""

_threads_lock = threading.Lock()


@contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Run the body on ``threads`` torch threads, then restore the process's count.

    Torch's count is the process's: fits in threads of one process take turns here, so
    one never restores a count under another still running.
    """
    with _threads_lock:
        before = torch.get_num_threads()
        torch.set_num_threads(threads)
        try:
            yield
        finally:
            torch.set_num_threads(before)


def fit(job: FitJob) -> tuple[SavedModel, float]:
    """Build the job's model from its preset and fit it on :data:`FIT_THREADS` torch
    threads; the model and the seconds."""
    with torch_threads(FIT_THREADS):
        start = time.perf_counter()
        model = job.preset(job.kind, job.seed)
        model.fit(job.X, job.Y)
        return model, time.perf_counter() - start


@dataclass
class _Done:
    """A refit that has already run (in process): its model or what it raised."""

    fitted: Fitted | None = None
    error: BaseException | None = None

    def done(self) -> bool:
        return True

    def result(self) -> Fitted:
        if self.error is not None:
            raise self.error
        assert self.fitted is not None
        return self.fitted


def fit_in_process(job: FitJob) -> PendingFit:
    """Fit now, in the calling thread (the learner's background thread in the console)."""
    try:
        model, seconds = fit(job)
    except Exception as exc:  # handed to the learner, which records it
        return _Done(error=exc)
    return _Done(Fitted(model=model, pid=os.getpid(), node="", fit_s=seconds))


def fit_to_checkpoint(job: FitJob) -> tuple[bytes, int, str, float]:
    """The Ray task's body: fit the job and return the model as a checkpoint blob
    (:func:`~app.services.checkpoints.to_bytes`, member :data:`MODEL_MEMBER`, the keys
    of the rows it learned), the worker's pid, its Ray node id and the fit's seconds."""
    import ray  # on a Ray worker, where Ray is loaded already

    # Ray hands the arrays over read-only, straight from its object store; the model
    # keeps its training rows, so it gets its own writable copies
    job = replace(job, X=np.array(job.X), Y=np.array(job.Y))
    model, seconds = fit(job)
    blob = checkpoints.to_bytes({MODEL_MEMBER: model}, job.keys())
    return blob, os.getpid(), ray.get_runtime_context().get_node_id(), seconds


def read_fitted(job: FitJob, blob: bytes, pid: int, node: str, fit_s: float) -> Fitted:
    """The model a worker returned for ``job``, read back in the front.

    Raises:
        checkpoints.CheckpointError: the blob is unreadable, or its model learned other
            rows than the job's.
    """
    found = checkpoints.from_bytes(blob, {MODEL_MEMBER: job.loader})
    if list(found.keys) != job.keys():
        raise checkpoints.CheckpointError(
            f"the refit learned {len(found.keys)} rows that are not the {job.X.shape[0]} "
            "rows it was sent"
        )
    return Fitted(model=found.models[MODEL_MEMBER], pid=pid, node=node, fit_s=fit_s)


@dataclass
class _RayPending:
    """A refit running as a Ray task; :meth:`result` waits for it and reads it back."""

    job: FitJob
    ref: Any  # ray.ObjectRef
    timeout_s: float

    def done(self) -> bool:
        import ray

        ready, _ = ray.wait([self.ref], timeout=0)
        return bool(ready)

    def result(self) -> Fitted:
        import ray

        try:
            blob, pid, node, seconds = ray.get(self.ref, timeout=self.timeout_s)
        except ray.exceptions.GetTimeoutError:
            ray.cancel(self.ref, force=True)  # never installed now: free its worker
            raise
        return read_fitted(self.job, blob, pid, node, seconds)


@dataclass
class RayFits:
    """A fit executor that runs each refit as a Ray task (``ray.init`` must have run).

    Args:
        num_cpus: CPUs the task reserves (the fit itself runs on :data:`FIT_THREADS`
            torch threads, as it would in process).
        resources: custom resources the task needs, to place it on a node that has them
            (``{"second": 0.5}`` in the two-node test; none: any node).
        max_retries: times Ray retries the task when its worker dies (not when the fit
            raises: that is recorded and the old model kept).
        timeout_s: longest wait for a refit, from its submission (queued behind other
            tasks, or placed where no node has its resources, it would otherwise hold
            off every later refit of its learner for good): then it is cancelled and
            recorded as failed (``GetTimeoutError``), and the next due refit may start.
    """

    num_cpus: float = 1.0
    resources: Mapping[str, float] = field(default_factory=dict)
    max_retries: int = 1
    timeout_s: float = 1800.0
    _remote: Any = field(default=None, init=False, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.num_cpus > 0:
            raise ValueError(f"num_cpus must be positive, got {self.num_cpus!r}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {self.timeout_s!r}")
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be 0 or more, got {self.max_retries!r}")
        for name, amount in self.resources.items():
            if not amount > 0:
                raise ValueError(f"resources[{name!r}] must be positive, got {amount!r}")

    def __call__(self, job: FitJob) -> PendingFit:
        """Submit ``job`` as a Ray task; returns at once.

        Raises:
            RuntimeError: Ray is not initialised in this process.
        """
        import ray

        if not ray.is_initialized():
            raise RuntimeError("RayFits needs ray.init() in this process first")
        with self._lock:
            if self._remote is None:
                self._remote = ray.remote(fit_to_checkpoint)
            remote = self._remote
        ref = remote.options(
            num_cpus=self.num_cpus,
            resources=dict(self.resources),
            max_retries=self.max_retries,
            name=f"refit-{job.kind}",
        ).remote(job)
        return _RayPending(job=job, ref=ref, timeout_s=self.timeout_s)
