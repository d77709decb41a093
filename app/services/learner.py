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

Model versions are stored at every answer (the error it corrected, for the
learning curve) without parameters, and with parameters whenever the population
model is fitted (:data:`models.hierarchy.HierarchicalPreference.learn_after_rows`
answers) and at every background refit (every :data:`REFIT_EVERY` population
answers; it replaces the model only if, on the most recent answers held out, it
is no worse than the online model was before learning them).
"""

from __future__ import annotations

import logging
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from db import Database
from db.learning import add_model_version, study_training_rows
from db.records import BEHAVIOUR_COLUMNS, add_study_event
from models import LinearPreference, PreferenceGP
from models.base import behaviour_prior_sd
from models.hierarchy import (
    POPULATION_PRIOR,
    POPULATION_PRIOR_LINEAR,
    HierarchicalPreference,
    LinkModel,
)
from sim.behaviour import DEFAULT, RANGE_HIGH, RANGE_LOW, Behaviour
from sim.descriptors import DESCRIPTOR_NAMES
from sim.protocols import PreferenceEstimate
from sim.site import SCENE_TYPES

logger = logging.getLogger(__name__)

ModelKind = Literal["plba", "linear", "fixed", "last_answer"]
MODEL_KINDS: tuple[str, ...] = get_args(ModelKind)

REFIT_EVERY = 10
"""Population answers between background refits of a learned population model."""
HOLDOUT_FRACTION = 0.2
"""Share of the most recent population answers held out to validate a refit."""
LEARN_AFTER_ROWS = 40
"""Population answers from which the population model learns its hyperparameters."""

_UNIFORM_VAR = (RANGE_HIGH - RANGE_LOW) ** 2 / 12.0
_SCALE = RANGE_HIGH - RANGE_LOW
_BOUNDS = np.c_[RANGE_LOW, RANGE_HIGH]


_SCENE_COLUMNS = slice(
    DESCRIPTOR_NAMES.index(f"scene_{SCENE_TYPES[0]}"),
    DESCRIPTOR_NAMES.index(f"scene_{SCENE_TYPES[0]}") + len(SCENE_TYPES),
)


def scaled_error(predicted: NDArray[np.float64], observed: NDArray[np.float64]) -> float:
    """Mean squared error over behaviours, each divided by its range (0 … 1)."""
    return float(np.mean(((predicted - observed) / _SCALE) ** 2))


def learned_population(kind: Literal["plba", "linear"], seed: int = 0) -> LinkModel:
    """The console's population model that learns its hyperparameters (one preset,
    used by the console and by :mod:`app.closed_loop`)."""
    if kind == "plba":
        return PreferenceGP(
            seed=seed, iterations=300, output_scale=behaviour_prior_sd(), output_bounds=_BOUNDS
        )
    return LinearPreference(seed=seed, output_bounds=_BOUNDS)


PLACE_WEIGHT = 0.5
"""Relevance of the place descriptors against the scene indicators (weight 1) in the
fixed kernels: a lengthscale twice as long along them, so predictions vary little
inside a scene segment and mostly between scene types."""


def input_weights() -> NDArray[np.float64]:
    """``(D,)`` the fixed kernels' input weights (:data:`PLACE_WEIGHT`; scenes 1)."""
    weights = np.full(len(DESCRIPTOR_NAMES), PLACE_WEIGHT)
    weights[_SCENE_COLUMNS] = 1.0
    return weights


def hierarchical_model(
    kind: Literal["plba", "linear"], seed: int = 0, *, learn_after_rows: int = LEARN_AFTER_ROWS
) -> HierarchicalPreference:
    """The console's model of a ``plba`` or ``linear`` condition (one preset)."""
    return HierarchicalPreference(
        input_weights=input_weights(),
        bounds=_BOUNDS,
        prior_mean=DEFAULT.to_array(),
        population_prior=POPULATION_PRIOR if kind == "plba" else POPULATION_PRIOR_LINEAR,
        make_learned=lambda: learned_population(kind, seed),
        learn_after_rows=learn_after_rows,
    )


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


class StudyLearner:
    """The preference model of one study and condition.

    Args:
        database: where feedback is read from and model versions are written
            (``None``: nothing is stored, as in :mod:`app.closed_loop`).
        study_id: the study.
        condition: the condition whose feedback trains this model.
        yoked: raise questions on a ``plba`` schedule model of the same answers.
        refit_every: population answers between background refits (0: none).
        background: run population updates and refits in a background thread (the
            console) or in the caller's (closed-loop evaluation, tests).
        seed: seeds the models.
        prior_study_id: an earlier study whose answers (every condition's, pilots
            excluded) the population starts from.
        learn_after_rows: population answers from which the population model learns
            its hyperparameters.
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
    ) -> None:
        self._database = database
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
        self._model, self._schedule = self._new_models()
        self._answers: dict[str, list[_Answer]] = {}
        self._population: list[_Answer] = []
        self._rows_at_fit = 0
        self._worker: threading.Thread | None = None
        self._generation = 0

    def _new_models(self) -> tuple[HierarchicalPreference | None, HierarchicalPreference | None]:
        """The condition's model and the model whose uncertainty schedules its questions
        (a plba model of the same answers when yoked, else the model itself)."""
        model = self._new_model(self.kind)
        schedule = self._new_model("plba") if self.yoked and self.kind != "plba" else model
        return model, schedule

    def _new_model(self, kind: ModelKind) -> HierarchicalPreference | None:
        if kind not in ("plba", "linear"):
            return None
        return hierarchical_model(kind, self._seed, learn_after_rows=self._learn_after_rows)  # type: ignore[arg-type]

    @property
    def num_data(self) -> int:
        """Answers learned: the population's plus every live session's."""
        with self._lock:
            return len(self._population) + sum(len(a) for a in self._answers.values())

    @property
    def num_population(self) -> int:
        return len(self._population)

    # --------------------------------------------------------------- loading
    def load(self) -> None:
        """Rebuild from every stored answer of the study's condition: the answers of
        ended sessions train the population, a running session's its own effect."""
        if self._database is None:
            return
        rows = study_training_rows(self._database, self.study_id, self.condition)
        if self.prior_study_id is not None:
            prior = study_training_rows(self._database, self.prior_study_id)
            rows = [{**r, "session_state": "finished"} for r in prior] + rows
        with self._lock:
            self._generation += 1
            self._model, self._schedule = self._new_models()
            self._answers, self._population = {}, []
            ended: list[_Answer] = []
            for r in rows:
                answer = _Answer(
                    session_id=str(r["session_id"]),
                    descriptors=np.asarray(r["descriptors"], dtype=np.float64),
                    behaviour=np.array(
                        [r[f"pref_{n}"] for n in BEHAVIOUR_COLUMNS], dtype=np.float64
                    ),
                    scene=str(r["scene"]),
                    error_before=None,
                )
                if r["session_state"] in ("created", "running"):
                    self._answers.setdefault(answer.session_id, []).append(answer)
                    for model in self._models():
                        model.add_answer(answer.session_id, answer.descriptors, answer.behaviour)
                else:
                    ended.append(answer)
            self._teach_population(ended, store=True)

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
        error of the prediction it corrected (:func:`scaled_error`)."""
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
            self._store("update", {"error_before": error}, params=False)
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
        if self._background:
            self.wait()
            self._worker = threading.Thread(
                target=self._teach_population,
                args=(answers,),
                name=f"population-{self.study_id}-{self.condition}",
                daemon=True,
            )
            self._worker.start()
        else:
            self._teach_population(answers)
        return len(answers)

    def wait(self, timeout_s: float | None = None) -> None:
        """Wait for a background population update or refit."""
        worker = self._worker
        if worker is not None and worker is not threading.current_thread():
            worker.join(timeout_s)

    def _teach_population(self, answers: Sequence[_Answer], *, store: bool = False) -> None:
        with self._lock:
            generation = self._generation
            sessions = {a.session_id for a in answers}
            for each in self._models():
                for session in sessions:
                    each.drop_person(session)
                if answers:
                    each.add_population(
                        np.stack([a.descriptors for a in answers]),
                        np.stack([a.behaviour for a in answers]),
                    )
            self._population.extend(answers)
            model = self._model
            if model is None or not answers:
                return
            if model.learns_hyperparameters and self._rows_at_fit == 0:
                self._rows_at_fit = len(self._population)
                self._store("fit", {}, params=True)
            elif store:
                self._store("fit", {}, params=True)
            due = (
                model.learns_hyperparameters
                and self._refit_every > 0
                and len(self._population) - self._rows_at_fit >= self._refit_every
            )
        if due:
            self._refit(generation)

    def _refit(self, generation: int) -> None:
        """Fit a fresh population model off the lock; swap it in only if it validates."""
        with self._lock:
            population = list(self._population)
            model = self._model
        if model is None:
            return
        n = len(population)
        held = max(1, round(HOLDOUT_FRACTION * n))
        online = [a.error_before for a in population[n - held :] if a.error_before is not None]
        if not online:
            return
        X = np.stack([a.descriptors for a in population])
        Y = np.stack([a.behaviour for a in population])
        candidate = learned_population(self.kind, self._seed)  # type: ignore[arg-type]
        try:
            candidate.fit(X[: n - held], Y[: n - held])
            mean = candidate.predict_link(X[n - held :])[0]
        except (ValueError, RuntimeError):
            logger.exception("background refit of %s failed", self.study_id)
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
        online_error = float(np.mean(online))
        metrics = {"heldout": float(held), "refit_error": refit_error, "online_error": online_error}
        if not (finite and refit_error <= online_error):
            if self._database is not None:
                add_study_event(self._database, self.study_id, "model_refit_rejected", metrics)
            return
        with self._lock:
            if generation != self._generation:
                return  # the data changed under the refit (a withdrawal)
            candidate.update(X[n - held :], Y[n - held :])
            extra = self._population[n:]
            if extra:
                candidate.update(
                    np.stack([a.descriptors for a in extra]), np.stack([a.behaviour for a in extra])
                )
            model.replace_learned(candidate)
            self._rows_at_fit = len(self._population)
            self._store("refit", metrics, params=True)

    def _store(
        self, kind: Literal["fit", "update", "refit"], extra: dict[str, float], *, params: bool
    ) -> None:
        if self._database is None or (self._model is None and kind != "update"):
            return
        metrics: dict[str, float | str] = {
            "condition": self.condition,
            "num_data": float(self.num_data),
            "population": float(len(self._population)),
            **extra,
        }
        blob = self._model_bytes() if params else None
        add_model_version(
            self._database,
            study_id=self.study_id,
            kind=kind,
            num_data=self.num_data,
            metrics=metrics,
            params=blob,
        )

    def _model_bytes(self) -> bytes | None:
        model = self._model
        learned = None if model is None else model.learned
        if learned is None or not hasattr(learned, "save"):
            return None
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "model.pt"
            learned.save(path)
            return path.read_bytes()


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
    return SCENE_TYPES[int(np.argmax(descriptors[_SCENE_COLUMNS]))]


def _latest_for_scene(answers: Sequence[_Answer], scene: str) -> _Answer | None:
    for answer in reversed(answers):
        if answer.scene == scene:
            return answer
    return None
