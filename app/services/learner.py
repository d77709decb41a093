"""A study's preference learner: the model shared by the sessions of one condition.

Conditions:

* ``plba``: :class:`models.hierarchy.HierarchicalPreference` with PLBA's GP as the
  population model once the answers can support learning its hyperparameters;
* ``linear``: the same hierarchy with ridge regression as the population model;
* ``last_answer``: flies the participant's most recent answer for the current scene
  type (``DEFAULT`` before one), the naive comparison;
* ``fixed``: always ``DEFAULT``; answers are stored but never flown after their segment.

Each session sees the learner through :meth:`StudyLearner.for_session`, the
mission's :class:`sim.protocols.PreferenceSource`. A session's answers train its
participant effect at once and the population when the session ends
(:meth:`StudyLearner.end_session`), so nobody's answers are counted twice. In a
``yoked`` study every condition's questions are raised on the uncertainty of a
``plba`` model of the same answers (its *schedule* model), so every condition
gets the same question schedule; otherwise each condition's own uncertainty
decides (``last_answer``: 1 in a scene type not yet answered, else 0; ``fixed``:
always 1).

Model versions: every answer is a version without parameters (the error it
corrected, for the learning curve). A *checkpoint*, a version with the learned
population models' parameters (:mod:`app.services.checkpoints`), is written when the
population model is first fitted (:data:`LEARN_AFTER_ROWS` answers) and at every
accepted background refit (every :data:`REFIT_EVERY` population answers; a refit
replaces the model only if, on the most recent answers held out, it is no worse than
the online model was before learning them). A refit's fit runs where the learner's fit
executor puts it (:mod:`app.services.refits`: in the population thread by default, or
as a Ray task on a worker, waited for by a refit thread of its own so population
updates go on); the front validates, installs and checkpoints it. The first fit goes
through the executor too, outside the learner's lock (the population thread waits for
it; predictions and answers go on), and is adopted if the population is still the one
it was fitted on; only :meth:`StudyLearner.load` fits under the lock. Checkpoints are
serialised and written on the population thread or the refit thread (or the caller's,
without ``background``), never under the learner's lock, and never while a participant
who withdrew since may be inside the model. :meth:`StudyLearner.load` restores the
newest checkpoint of the condition whose answers are all still stored instead of
fitting again, and fits only when there is none (an unreadable one is recorded as a
``model_checkpoint_invalid`` event). :attr:`StudyLearner.version` names the checkpoint
that serves predictions.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from app.services import checkpoints
from app.services.checkpoints import Adopted, SavedModel, row_key
from app.services.refits import (
    FitExecutor,
    FitJob,
    PendingFit,
    PopulationKind,
    PopulationPreset,
    fit_in_process,
)
from db import Database
from db.failures import failure_payload
from db.live_loop import (
    add_checkpoint,
    add_model_version,
    study_training_rows,
    withdrawn_participants,
)
from db.records import BEHAVIOUR_COLUMNS, add_study_event
from models import LinearPreference, PreferenceGP, presets
from models.base import behaviour_prior_sd
from models.hierarchy import (
    POPULATION_PRIOR,
    POPULATION_PRIOR_LINEAR,
    HierarchicalPreference,
    LinkModel,
)
from sim.behaviour import DEFAULT, RANGE_HIGH, RANGE_LOW, Behaviour
from sim.descriptors import DESCRIPTOR_NAMES, SCENE_COLUMNS, TYPICAL_OF
from sim.protocols import PreferenceEstimate
from sim.site import SCENE_TYPES

logger = logging.getLogger(__name__)

ModelKind = Literal["plba", "linear", "fixed", "last_answer"]
MODEL_KINDS: tuple[str, ...] = get_args(ModelKind)

REFIT_EVERY = 10
"""Population answers between background refits of a learned population model."""
HOLDOUT_FRACTION = 0.2
"""Share of the most recent population answers held out to validate a refit."""
LEARN_AFTER_ROWS = presets.LEARN_AFTER_ROWS
"""Population answers from which the population model learns its hyperparameters."""

_UNIFORM_VAR = (RANGE_HIGH - RANGE_LOW) ** 2 / 12.0
_SCALE = RANGE_HIGH - RANGE_LOW
_BOUNDS = np.c_[RANGE_LOW, RANGE_HIGH]


_SCENE_INDICES = tuple(range(len(DESCRIPTOR_NAMES)))[SCENE_COLUMNS]


def scaled_error(predicted: NDArray[np.float64], observed: NDArray[np.float64]) -> float:
    """Mean squared error over behaviours, each divided by its range (0 … 1)."""
    return float(np.mean(((predicted - observed) / _SCALE) ** 2))


def learned_population(kind: Literal["plba", "linear"], seed: int = 0) -> SavedModel:
    """The console's population model that learns its hyperparameters (one preset,
    used by the console and by :mod:`app.closed_loop`)."""
    if kind == "plba":
        return presets.learned_gp(
            bounds=_BOUNDS,
            output_scale=behaviour_prior_sd(_BOUNDS),
            seed=seed,
            offset_columns=_SCENE_INDICES,
            linear_columns=presets.linear_columns(len(DESCRIPTOR_NAMES), TYPICAL_OF),
        )
    return LinearPreference(seed=seed, output_bounds=_BOUNDS)


PLACE_WEIGHT = presets.PLACE_WEIGHT
"""Relevance of the place descriptors against the scene indicators (weight 1) in the
fixed kernels (:data:`models.presets.PLACE_WEIGHT`)."""


def input_weights() -> NDArray[np.float64]:
    """``(D,)`` the fixed kernels' input weights (:data:`PLACE_WEIGHT`; scenes 1)."""
    return presets.input_weights(len(DESCRIPTOR_NAMES), SCENE_COLUMNS)


def hierarchical_model(
    kind: Literal["plba", "linear"],
    seed: int = 0,
    *,
    learn_after_rows: int = LEARN_AFTER_ROWS,
    make_learned: Callable[[], LinkModel] | None = None,
) -> HierarchicalPreference:
    """The console's model of a ``plba`` or ``linear`` condition (one preset);
    ``make_learned`` replaces :func:`learned_population` (a restored checkpoint)."""
    return presets.console_hierarchy(
        bounds=_BOUNDS,
        prior_mean=DEFAULT.to_array(),
        weights=input_weights(),
        output_scale=behaviour_prior_sd(_BOUNDS),
        seed=seed,
        make_learned=make_learned or (lambda: learned_population(kind, seed)),
        population_prior=POPULATION_PRIOR if kind == "plba" else POPULATION_PRIOR_LINEAR,
        learn_after_rows=learn_after_rows,
        scene_columns=_SCENE_INDICES,
        typical_of=TYPICAL_OF,
    )


_LOADERS: dict[str, checkpoints.Loader] = {
    "plba": PreferenceGP.load,
    "linear": LinearPreference.load,
}


def model_kind(condition: str) -> ModelKind:
    """The model kind of a study condition; ``ValueError`` naming ``condition`` if unknown."""
    if condition not in MODEL_KINDS:
        raise ValueError(f"condition must be one of {', '.join(MODEL_KINDS)}, got {condition!r}")
    return condition  # type: ignore[return-value]


@dataclass
class _Answer:
    session_id: str
    descriptors: NDArray[np.float64]
    behaviour: NDArray[np.float64]
    scene: str
    error_before: float | None

    @property
    def key(self) -> int:
        return row_key(self.descriptors, self.behaviour)


_Models = tuple[HierarchicalPreference | None, HierarchicalPreference | None]
"""A condition's model and its schedule model (the same object unless yoked)."""


@dataclass(frozen=True)
class _FirstFits:
    """Population models fitted off the lock on the population of ``population`` rows
    (of ``generation``) plus the answers being taught, by member name."""

    generation: int
    population: int
    models: dict[str, SavedModel]

    def adoptable(self, generation: int, population: int) -> dict[str, SavedModel]:
        """The models, if the population is still the one they were fitted on."""
        same = generation == self.generation and population == self.population
        return self.models if same else {}


@dataclass(frozen=True)
class _RefitPlan:
    """A refit under way: its job, the model it may replace, the population it was
    planned on (``X``: every row's population inputs, ``Y``: its answer; the last
    ``held`` held out of the fit) and the online errors of the held-out answers."""

    job: FitJob
    model: HierarchicalPreference
    X: NDArray[np.float64]
    Y: NDArray[np.float64]
    held: int
    online: list[float]


@dataclass(frozen=True)
class _Snapshot:
    """What a checkpoint stores, taken under the learner's lock and written after it."""

    kind: Literal["fit", "refit"]
    models: dict[str, SavedModel]
    population: tuple[_Answer, ...]
    num_data: int
    metrics: dict[str, float]
    generation: int


class StudyLearner:
    """The preference model of one study and condition.

    Args:
        database: where feedback is read from and model versions are written
            (``None``: nothing is stored, as in :mod:`app.closed_loop`).
        study_id: the study.
        condition: the condition whose feedback trains this model.
        yoked: raise questions on a ``plba`` schedule model of the same answers.
        refit_every: population answers between background refits (0: none).
        background: run population updates, refits and checkpoint writes in a
            background thread (the console) or in the caller's (closed-loop
            evaluation, tests).
        seed: seeds the models.
        prior_study_id: an earlier study whose answers (every condition's, pilots
            excluded) the population starts from.
        learn_after_rows: population answers from which the population model learns
            its hyperparameters.
        population: the preset of the population model that learns them (None:
            :func:`learned_population`); refits build theirs from it too.
        fit_executor: where full refits are fitted (:mod:`app.services.refits`):
            :func:`~app.services.refits.fit_in_process` (None, the default: in the
            background thread) or a :class:`~app.services.refits.RayFits` (a Ray task on
            a worker); :attr:`fit_executor` may be replaced (a refit under way
            finishes where it started).
    """

    def __init__(
        self,
        database: Database | None,
        study_id: str,
        condition: str,
        *,
        yoked: bool = False,
        refit_every: int = REFIT_EVERY,
        background: bool = True,
        seed: int = 0,
        prior_study_id: str | None = None,
        learn_after_rows: int = LEARN_AFTER_ROWS,
        population: PopulationPreset | None = None,
        fit_executor: FitExecutor | None = None,
    ) -> None:
        self._database = database
        self.fit_executor: FitExecutor = fit_executor or fit_in_process
        """Where full refits are fitted (see the class's arguments)."""
        self._population_preset = population
        self.prior_study_id = prior_study_id
        self.study_id = study_id
        self.condition = condition
        self.kind = model_kind(condition)
        self._seed = seed
        self._learn_after_rows = learn_after_rows
        self._refit_every = refit_every
        self._background = background
        self._lock = threading.RLock()
        self.yoked = yoked
        self._adopting: dict[str, SavedModel] = {}
        """First fits made off the lock, by member, while they are taught (under it)."""
        self._model, self._schedule = self._new_models()
        self._answers: dict[str, list[_Answer]] = {}
        self._population: list[_Answer] = []
        self._rows_at_fit = 0
        self._worker: threading.Thread | None = None
        self._worker_lock = threading.Lock()
        """Orders background work: held while one task is chained after the previous."""
        self._refitting = False
        """A refit is running (at most one at a time; under the lock)."""
        self._refit_waiter: threading.Thread | None = None
        """Waits for a refit fitted elsewhere (a Ray task) and installs it."""
        self._generation = 0
        self._version: int | None = None
        self._withdrawn = 0 if database is None else self._count_withdrawn(database)

    def _new_models(self, restored: dict[str, SavedModel] | None = None) -> _Models:
        """The condition's model and the model whose uncertainty schedules its questions
        (a plba model of the same answers when yoked, else the model itself); with
        ``restored``, each takes over the population model of that name when fitted."""
        restored = restored or {}
        model = self._new_model("model", self.kind, restored.get("model"))
        schedule = (
            self._new_model("schedule", "plba", restored.get("schedule"))
            if self.yoked and self.kind != "plba"
            else model
        )
        return model, schedule

    def _new_model(
        self, name: str, kind: ModelKind, restored: SavedModel | None
    ) -> HierarchicalPreference | None:
        """The member ``name``'s model; its population model is fitted where the
        hierarchy first learns (the preset's), or adopted from a first fit made off the
        lock (:meth:`_fit_first`) or from ``restored``."""
        if kind != "plba" and kind != "linear":
            return None
        preset, seed = self._population_preset, self._seed

        def learned() -> LinkModel:
            adopted = self._adopting.get(name)
            if adopted is not None:
                return Adopted(adopted)
            return (preset or learned_population)(kind, seed)

        return hierarchical_model(
            kind,
            seed,
            learn_after_rows=self._learn_after_rows,
            make_learned=learned if restored is None else (lambda: Adopted(restored)),
        )

    def _named_models(self) -> dict[str, HierarchicalPreference]:
        """The models a checkpoint holds the population models of, by member name."""
        named = {"model": self._model, "schedule": self._schedule}
        if self._schedule is self._model:
            del named["schedule"]
        return {name: m for name, m in named.items() if m is not None}

    def _learned_models(self) -> dict[str, SavedModel]:
        """The named models' population models that learn their hyperparameters."""
        out: dict[str, SavedModel] = {}
        for name, model in self._named_models().items():
            learned = model.learned
            if learned is not None and hasattr(learned, "save"):
                out[name] = learned  # type: ignore[assignment]
        return out

    def _count_withdrawn(self, database: Database) -> int:
        return withdrawn_participants(database, self._study_ids())

    def _study_ids(self) -> list[str]:
        return [self.study_id] + ([self.prior_study_id] if self.prior_study_id else [])

    @property
    def num_data(self) -> int:
        """Answers learned: the population's plus every live session's."""
        with self._lock:
            return len(self._population) + sum(len(a) for a in self._answers.values())

    @property
    def num_population(self) -> int:
        return len(self._population)

    @property
    def version(self) -> int | None:
        """The id of the ``model_versions`` checkpoint whose population model (and in a
        yoked study the schedule model) serves predictions now, updated online with the
        answers learned since; ``None`` before a population model is learned (the
        prior), for ``fixed`` and ``last_answer`` unless yoked, and when the checkpoint
        could not be stored. Between a fit and the write of its checkpoint (the time to
        serialise it) the previous value stands."""
        return self._version

    # --------------------------------------------------------------- loading
    def load(self) -> None:
        """Rebuild from every stored answer of the study's condition: the answers of
        ended sessions train the population, a running session's its own effect.

        The population models come from the newest checkpoint of the condition whose
        answers are all still stored (the answers stored since are taught as updates);
        only without one are they fitted, and the fit is checkpointed."""
        if self._database is None:
            return
        withdrawn = self._count_withdrawn(self._database)
        rows = study_training_rows(self._database, self.study_id, self.condition)
        if self.prior_study_id is not None:
            prior = study_training_rows(self._database, self.prior_study_id)
            rows = [{**r, "session_state": "finished"} for r in prior] + rows
        running: list[_Answer] = []
        ended: list[_Answer] = []
        stale = [r for r in rows if len(r["descriptors"]) != len(DESCRIPTOR_NAMES)]
        if stale:
            # stored before the descriptors had their scene-typical values: other inputs
            logger.warning(
                "%s (%s): %d answers with %d descriptors, not the %d of now, left out",
                self.study_id,
                self.condition,
                len(stale),
                len(stale[0]["descriptors"]),
                len(DESCRIPTOR_NAMES),
            )
            rows = [r for r in rows if len(r["descriptors"]) == len(DESCRIPTOR_NAMES)]
        for r in rows:
            answer = _Answer(
                session_id=str(r["session_id"]),
                descriptors=np.asarray(r["descriptors"], dtype=np.float64),
                behaviour=Behaviour.from_array([r[f"pref_{n}"] for n in BEHAVIOUR_COLUMNS])
                .clipped()
                .to_array(),  # as learn() learned it
                scene=str(r["scene"]),
                error_before=None,
            )
            live = r["session_state"] in ("created", "running")
            (running if live else ended).append(answer)
        events: list[checkpoints.Event] = []
        with self._lock:
            self._generation += 1
            self._withdrawn = withdrawn
            self._version = None
            self._rows_at_fit = 0
            self._answers, self._population = {}, []
            restored = self._restore(ended, events)
            if restored is None:
                self._model, self._schedule = self._new_models()
                snapshot = self._teach_locked(ended)
            else:
                snapshot = None
            for answer in running:
                self._answers.setdefault(answer.session_id, []).append(answer)
                for model in self._models():
                    model.add_answer(answer.session_id, answer.descriptors, answer.behaviour)
        for kind, payload in events:
            add_study_event(self._database, self.study_id, kind, payload)
        if snapshot is not None:
            self._in_background(self._write_checkpoint, snapshot)
        elif restored is None and ended and self._model is not None:
            # the rebuild on record, as a version without parameters (the prior)
            self._add_version("fit", {})

    def _restore(self, population: list[_Answer], events: list[checkpoints.Event]) -> int | None:
        """Install the newest usable checkpoint's models, taught ``population``; returns
        its id (``None``: none is usable, nothing changed). Appends to ``events`` the
        study events to record (after the lock: call under it)."""
        assert self._database is not None
        if not population:
            return None
        names = self._named_models()
        loaders = {"model": _LOADERS.get(self.kind), "schedule": _LOADERS["plba"]}

        def install(
            found: checkpoints.Checkpoint, order: list[int]
        ) -> tuple[_Models, list[_Answer], int]:
            models = self._new_models(found.models)
            fresh = {"model": models[0], "schedule": models[1]}
            ordered = [population[i] for i in order]
            checkpoints.teach_restored(
                {name: m for name in names if (m := fresh[name]) is not None},
                found,
                np.stack([a.descriptors for a in ordered]),
                np.stack([a.behaviour for a in ordered]),
            )
            return models, ordered, len(found.keys)

        restored = checkpoints.restore_newest(
            self._database,
            study_id=self.study_id,
            condition=self.condition,
            keys=[a.key for a in population],
            loaders={n: f for n, f in loaders.items() if f is not None and n in names},
            install=install,
            events=events,
        )
        if restored is None:
            return None
        version_id, ((self._model, self._schedule), self._population, self._rows_at_fit) = restored
        self._version = version_id
        return version_id

    def _models(self) -> list[HierarchicalPreference]:
        out = [m for m in (self._model, self._schedule) if m is not None]
        return out if len(out) < 2 or out[0] is not out[1] else out[:1]

    # ------------------------------------------------------------ prediction
    def for_session(self, session_id: str) -> SessionPreference:
        """The :class:`sim.protocols.PreferenceSource` a session's mission uses."""
        return SessionPreference(self, session_id)

    def predict(
        self, session_id: str, descriptors: NDArray[np.float64], *, scene: str | None = None
    ) -> PreferenceEstimate:
        """The prediction for ``session_id``'s participant at ``descriptors (D,)`` in a
        scene segment of type ``scene`` (``None``: the scene the descriptors indicate)."""
        x = np.asarray(descriptors, dtype=np.float64)
        with self._lock:
            model, schedule = self._model, self._schedule
            answers = self._answers.get(session_id, [])
            scene_answer = _latest_for_scene(answers, scene or _scene_of(x))
        if model is not None:
            pred = model.predict(x[None, :], session_id)
            mean = np.clip(pred.mean[0], RANGE_LOW, RANGE_HIGH)
            var_f, unc = pred.var_f[0], pred.uncertainty[0]
        elif self.kind == "last_answer" and scene_answer is not None:
            mean, var_f, unc = scene_answer.behaviour, np.zeros(5), np.zeros(5)
        else:
            mean, var_f, unc = DEFAULT.to_array(), _UNIFORM_VAR.copy(), np.ones(5)
        if schedule is not None and schedule is not model:
            unc = schedule.predict(x[None, :], session_id).uncertainty[0]
        return PreferenceEstimate(mean=Behaviour.from_array(mean), var_f=var_f, uncertainty=unc)

    # -------------------------------------------------------------- learning
    def learn(
        self,
        session_id: str,
        descriptors: NDArray[np.float64],
        preferred: Behaviour,
        *,
        scene: str | None = None,
    ) -> float | None:
        """Learn one answered query of ``session_id`` at ``descriptors (D,)`` in a segment
        of type ``scene`` (``None``: the scene the descriptors indicate); returns the
        error of the prediction it corrected (:func:`scaled_error`), stored as a model
        version without parameters after the learner's lock is released."""
        x = np.asarray(descriptors, dtype=np.float64)
        y = preferred.clipped().to_array()
        scene = scene or _scene_of(x)
        before = self.predict(session_id, x, scene=scene).mean.to_array()
        error = scaled_error(before, y)
        with self._lock:
            answer = _Answer(session_id, x, y, scene, error)
            self._answers.setdefault(session_id, []).append(answer)
            for model in self._models():
                model.add_answer(session_id, x, y)
            counts = self._counts()
        self._add_version("update", {"error_before": error}, counts=counts)
        return error

    def end_session(self, session_id: str) -> int:
        """The session has ended: its answers join the population (in the background
        when the learner was built so). Returns how many."""
        with self._lock:
            answers = self._answers.pop(session_id, [])
        if not answers:
            for model in self._models():
                model.drop_person(session_id)
            return 0
        self._in_background(self._teach_population, answers)
        return len(answers)

    def wait(self, timeout_s: float | None = None) -> None:
        """Wait for a background population update, refit or checkpoint write, and for
        a refit fitted elsewhere (a Ray task) to be installed or dropped."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s

        def left() -> float | None:
            return None if deadline is None else max(0.0, deadline - time.monotonic())

        self._wait_worker(left())
        waiter = self._refit_waiter  # published only once started (see _refit)
        if waiter is not None and waiter is not threading.current_thread():
            waiter.join(left())

    def _wait_worker(self, timeout_s: float | None = None) -> None:
        worker = self._worker  # only ever a started thread (see _in_background)
        if worker is not None and worker is not threading.current_thread():
            worker.join(timeout_s)

    def _in_background(self, target: Callable[..., None], *args: object) -> None:
        """Run ``target(*args)`` after the previous background work, in a thread of its
        own when the learner was built with ``background``, else now.

        Sessions end concurrently: one lock chains each task after the one before, and
        a thread is published in ``_worker`` only once it has started, so a concurrent
        :meth:`wait` never joins a thread that has not started."""
        if not self._background:
            target(*args)
            return
        with self._worker_lock:
            self._wait_worker()  # not a refit fitted elsewhere: that one waits apart
            worker = threading.Thread(
                target=target,
                args=args,
                name=f"population-{self.study_id}-{self.condition}",
                daemon=True,
            )
            worker.start()
            self._worker = worker

    def _teach_population(self, answers: Sequence[_Answer]) -> None:
        first = self._fit_first(answers)
        with self._lock:
            generation = self._generation
            adopt = first.adoptable(generation, len(self._population)) if first else {}
            snapshot = self._teach_locked(answers, adopt)
            model = self._model
            due = (
                model is not None
                and model.learns_hyperparameters
                and self._refit_every > 0
                and len(self._population) - self._rows_at_fit >= self._refit_every
                and not self._refitting
            )
            self._refitting = self._refitting or due
        try:
            if snapshot is not None:
                self._write_checkpoint(snapshot)
        except BaseException:
            if due:
                self._end_refit()
            raise
        if due:
            self._refit(generation)

    def _teach_locked(
        self, answers: Sequence[_Answer], adopt: dict[str, SavedModel] | None = None
    ) -> _Snapshot | None:
        """Teach every model the population ``answers``; the checkpoint to write when a
        population model began to learn its hyperparameters now. A member whose model
        starts learning them takes over its first fit from ``adopt`` (fitted off the
        lock on these very rows) instead of fitting here. Call under the lock."""
        sessions = {a.session_id for a in answers}
        learning = set(self._learned_models())
        self._adopting = dict(adopt or {})
        try:
            for each in self._models():
                for session in sessions:
                    each.drop_person(session)
                if answers:
                    each.add_population(
                        np.stack([a.descriptors for a in answers]),
                        np.stack([a.behaviour for a in answers]),
                    )
        finally:
            self._adopting = {}
        for name, each in self._named_models().items():
            wrapper = each.learned
            if isinstance(wrapper, Adopted) and wrapper.model is (adopt or {}).get(name):
                each.replace_learned(wrapper.model)
        self._population.extend(answers)
        started = set(self._learned_models()) - learning
        if not started:
            return None
        self._rows_at_fit = len(self._population)
        return self._snapshot("fit", {})

    def _fit_first(self, answers: Sequence[_Answer]) -> _FirstFits | None:
        """Fit, off the lock and where :attr:`fit_executor` puts it, the population
        models that teaching ``answers`` makes learn their hyperparameters (their first
        fit, on every population answer), so predictions and answers go on meanwhile;
        ``None`` when none starts now, or when a fit elsewhere fails (then the hierarchy
        fits under the lock, as it always could)."""
        if not answers:
            return None
        with self._lock:
            generation, size = self._generation, len(self._population)
            starting = {
                name: each
                for name, each in self._named_models().items()
                if each.learned is None
                and each.num_population == size
                and size + len(answers) >= each.learn_after_rows
            }
            rows = [*self._population, *answers]
        if not starting:
            return None
        Y = np.stack([a.behaviour for a in rows])
        raw = np.stack([a.descriptors for a in rows])
        try:
            pending: dict[str, PendingFit] = {}
            for name, each in starting.items():
                # "model" is the condition's own (plba or linear), "schedule" a plba
                kind: PopulationKind = (
                    "linear" if name == "model" and self.kind == "linear" else "plba"
                )
                job = FitJob(
                    kind=kind,
                    seed=self._seed,
                    X=each.population_inputs(raw),
                    Y=Y,
                    preset=self._population_preset or learned_population,
                    loader=_LOADERS[kind],
                )
                pending[name] = self.fit_executor(job)
            models = {name: p.result().model for name, p in pending.items()}
        except Exception:
            logger.warning(
                "first fit of %s (%s) off the lock failed; fitting under it",
                self.study_id,
                self.condition,
                exc_info=True,
            )
            return None
        return _FirstFits(generation=generation, population=size, models=models)

    def _snapshot(self, kind: Literal["fit", "refit"], metrics: dict[str, float]) -> _Snapshot:
        return _Snapshot(
            kind=kind,
            models=self._learned_models(),
            population=tuple(self._population),
            num_data=self.num_data,
            metrics=metrics,
            generation=self._generation,
        )

    def _refit(self, generation: int) -> None:
        """Start a full refit of the population model (called with :attr:`_refitting`
        set): its fit runs where :attr:`fit_executor` puts it, and it is installed by
        :meth:`_finish_refit`, here when the fit ran here (or without ``background``),
        else by a waiter thread, so a refit fitted elsewhere holds up no population
        update, mission or request."""
        try:
            plan = self._refit_plan()
            pending = None if plan is None else self._submit_refit(plan)
            elsewhere = pending is not None and self._background and not pending.done()
        except BaseException:
            self._end_refit()
            raise
        if plan is None or pending is None:
            self._end_refit()
            return
        if elsewhere:
            waiter = threading.Thread(
                target=self._finish_refit,
                args=(pending, plan, generation),
                name=f"refit-{self.study_id}-{self.condition}",
                daemon=True,
            )
            waiter.start()
            self._refit_waiter = waiter
            return
        self._finish_refit(pending, plan, generation)

    def _refit_plan(self) -> _RefitPlan | None:
        """What a refit fits and validates on, from the population now (``None``: the
        condition has no model to refit, or no held-out answer was predicted online)."""
        with self._lock:
            population = list(self._population)
            model = self._model
        if model is None or (self.kind != "plba" and self.kind != "linear"):
            return None
        n = len(population)
        held = max(1, round(HOLDOUT_FRACTION * n))
        online = [a.error_before for a in population[n - held :] if a.error_before is not None]
        if not online:
            return None
        # the population model is fitted, queried and updated on the hierarchy's inputs
        X = model.population_inputs(np.stack([a.descriptors for a in population]))
        Y = np.stack([a.behaviour for a in population])
        job = FitJob(
            kind=self.kind,
            seed=self._seed,
            X=X[: n - held],
            Y=Y[: n - held],
            preset=self._population_preset or learned_population,
            loader=_LOADERS[self.kind],
        )
        return _RefitPlan(job=job, model=model, X=X, Y=Y, held=held, online=online)

    def _submit_refit(self, plan: _RefitPlan) -> PendingFit | None:
        try:
            return self.fit_executor(plan.job)
        except Exception as exc:  # e.g. Ray is down: keep the model, record why
            self._refit_failed(exc, plan)
            return None

    def _end_refit(self) -> None:
        with self._lock:
            self._refitting = False

    def _finish_refit(self, pending: PendingFit, plan: _RefitPlan, generation: int) -> None:
        """Validate the refit on the held-out answers and swap it in only if it is no
        worse, after its checkpoint is written (so :attr:`version` names it from the swap
        on); dropped if a withdrawal or newer answers overtook it meanwhile."""
        try:
            self._install_refit(pending, plan, generation)
        finally:
            self._end_refit()

    def _install_refit(self, pending: PendingFit, plan: _RefitPlan, generation: int) -> None:
        X, Y, held, model = plan.X, plan.Y, plan.held, plan.model
        n = X.shape[0]
        try:
            fitted = pending.result()
            candidate = fitted.model
            mean = candidate.predict_link(X[n - held :])[0]
        except Exception as exc:  # the fit failed, here or on a worker
            self._refit_failed(exc, plan)
            return
        low, span = RANGE_LOW, RANGE_HIGH - RANGE_LOW
        predicted = low + span / (1.0 + np.exp(-mean))
        finite = bool(np.all(np.isfinite(predicted)))
        refit_error = (
            float(
                np.mean([scaled_error(p, y) for p, y in zip(predicted, Y[n - held :], strict=True)])
            )
            if finite
            else float("inf")
        )
        online_error = float(np.mean(plan.online))
        metrics = {
            "heldout": float(held),
            "refit_error": refit_error,
            "online_error": online_error,
            "fit_s": fitted.fit_s,
        }
        if not (finite and refit_error <= online_error):
            if self._database is not None:
                add_study_event(self._database, self.study_id, "model_refit_rejected", metrics)
            return
        candidate.update(X[n - held :], Y[n - held :])
        with self._lock:
            if generation != self._generation:
                return  # the data changed under the refit (a withdrawal)
            extra = self._population[n:]
            snapshot = self._snapshot("refit", metrics)
        if extra:
            candidate.update(
                model.population_inputs(np.stack([a.descriptors for a in extra])),
                np.stack([a.behaviour for a in extra]),
            )
        version = self._store_checkpoint(
            replace(snapshot, models={**snapshot.models, "model": candidate})
        )
        with self._lock:
            if generation != self._generation or len(self._population) != n + len(extra):
                return
            model.replace_learned(candidate)
            self._rows_at_fit = len(self._population)
            self._version = version

    def _refit_failed(self, exc: BaseException, plan: _RefitPlan) -> None:
        """Log a refit that failed and record it as a ``model_refit_failed`` study event
        with its cause; the learner keeps serving the model it has."""
        logger.error(
            "refit of %s (%s) failed; the model in place stays",
            self.study_id,
            self.condition,
            exc_info=exc,
        )
        if self._database is None:
            return
        payload = failure_payload(exc, condition=self.condition, rows=float(plan.job.X.shape[0]))
        try:
            add_study_event(self._database, self.study_id, "model_refit_failed", payload)
        except Exception:
            logger.exception("study %s: could not record a failed refit", self.study_id)

    # ---------------------------------------------------------------- storing
    def _counts(self) -> tuple[int, int]:
        """``(num_data, population)`` now (under the lock)."""
        return self.num_data, len(self._population)

    def _add_version(
        self,
        kind: Literal["fit", "update"],
        extra: dict[str, float],
        *,
        counts: tuple[int, int] | None = None,
    ) -> None:
        """Store a version without parameters (call without the lock)."""
        if self._database is None:
            return
        num_data, population = counts if counts is not None else self._counts()
        add_model_version(
            self._database,
            study_id=self.study_id,
            kind=kind,
            num_data=num_data,
            metrics={
                "condition": self.condition,
                "num_data": float(num_data),
                "population": float(population),
                **extra,
            },
            params=None,
            condition=self.condition,
        )

    def _write_checkpoint(self, snapshot: _Snapshot) -> None:
        """Store a fit's checkpoint and name it the serving version (without the lock)."""
        version = self._store_checkpoint(snapshot)
        with self._lock:
            if snapshot.generation == self._generation and all(
                self._learned_models().get(name) is model for name, model in snapshot.models.items()
            ):
                self._version = version

    def _store_checkpoint(self, snapshot: _Snapshot) -> int | None:
        """Serialise and store ``snapshot``; its row id, or ``None`` when not stored (no
        database, a participant withdrew meanwhile, or the write failed)."""
        if self._database is None or not snapshot.models:
            return None
        population = snapshot.population
        try:
            blob = checkpoints.to_bytes(snapshot.models, [a.key for a in population])
            return add_checkpoint(
                self._database,
                study_id=self.study_id,
                condition=self.condition,
                kind=snapshot.kind,
                num_data=snapshot.num_data,
                population_rows=len(population),
                metrics={
                    "condition": self.condition,
                    "num_data": float(snapshot.num_data),
                    "population": float(len(population)),
                    **snapshot.metrics,
                },
                params=blob,
                study_ids=self._study_ids(),
                withdrawn=self._withdrawn,
            )
        except (OSError, RuntimeError, sqlite3.Error):
            logger.exception("checkpoint of %s (%s) not stored", self.study_id, self.condition)
            return None


class SessionPreference:
    """One session's view of its condition's learner (a ``PreferenceSource``)."""

    def __init__(self, learner: StudyLearner, session_id: str) -> None:
        self.learner = learner
        self.session_id = session_id

    def predict(self, descriptors: NDArray[np.float64], *, scene: str) -> PreferenceEstimate:
        return self.learner.predict(self.session_id, descriptors, scene=scene)


def _scene_of(descriptors: NDArray[np.float64]) -> str:
    """The scene type of a place: the largest scene indicator among its descriptors
    (inside a tile its own indicator is the only one above the site mean)."""
    return SCENE_TYPES[int(np.argmax(descriptors[SCENE_COLUMNS]))]


def _latest_for_scene(answers: Sequence[_Answer], scene: str) -> _Answer | None:
    for answer in reversed(answers):
        if answer.scene == scene:
            return answer
    return None
