"""A study's preference learner: the model shared by the sessions of one condition.

It adapts a :class:`models.PreferenceModel` to the mission's
:class:`sim.protocols.PreferenceSource`, learns each answered query at once
(warm-started online update, DESIGN §2.3) and stores every version in the
database. Every :data:`REFIT_EVERY` answers a full refit runs in the
background and replaces the model only if it is valid: finite, and on the most
recent answers (held out of the refit) no worse than the online model was when
it predicted those same answers before learning them.
"""

from __future__ import annotations

import logging
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from db import Database
from db.learning import add_model_version, study_training_rows
from db.records import BEHAVIOUR_COLUMNS, add_study_event
from models import LinearPreference, PreferenceGP
from models.base import PreferenceModel
from sim.behaviour import DEFAULT, RANGE_HIGH, RANGE_LOW, Behaviour
from sim.protocols import PreferenceEstimate

logger = logging.getLogger(__name__)

ModelKind = Literal["plba", "linear", "fixed"]
ModelFactory = Callable[[], PreferenceModel | None]

REFIT_EVERY = 10
"""Answers between background refits."""
HOLDOUT_FRACTION = 0.2
"""Share of the most recent answers held out to validate a refit."""

# Before any feedback: the default behaviour with the variance of a uniform prior
# over each range, (high - low)^2 / 12, i.e. normalised variance 1 everywhere.
_UNIFORM_VAR = (RANGE_HIGH - RANGE_LOW) ** 2 / 12.0
_SCALE = RANGE_HIGH - RANGE_LOW


def model_factory(kind: ModelKind, seed: int = 0) -> ModelFactory:
    """A factory of fresh, unfitted models of ``kind`` (None: the fixed condition)."""

    def make() -> PreferenceModel | None:
        if kind == "plba":
            return PreferenceGP(
                seed=seed,
                output_scale=np.sqrt(_UNIFORM_VAR),
                output_bounds=np.c_[RANGE_LOW, RANGE_HIGH],
            )
        if kind == "linear":
            return LinearPreference(seed=seed)
        return None

    return make


def scaled_error(predicted: NDArray[np.float64], observed: NDArray[np.float64]) -> float:
    """Mean squared error over behaviours, each divided by its range (0 … 1)."""
    return float(np.mean(((predicted - observed) / _SCALE) ** 2))


class StudyLearner:
    """The preference model of one study and condition.

    Args:
        database: where feedback is read from and model versions are written.
        study_id: the study.
        condition: the condition whose feedback trains this model.
        factory: makes a fresh model (None for the fixed condition).
        refit_every: answers between background refits (0 turns them off).
    """

    def __init__(
        self,
        database: Database,
        study_id: str,
        condition: str,
        factory: ModelFactory,
        *,
        refit_every: int = REFIT_EVERY,
    ) -> None:
        self._database = database
        self.study_id = study_id
        self.condition = condition
        self._factory = factory
        self._refit_every = refit_every
        self._lock = threading.Lock()
        self._X: list[NDArray[np.float64]] = []
        self._Y: list[NDArray[np.float64]] = []
        # Prequential error of each row: the model's error on it before learning it.
        self._errors: list[float | None] = []
        self._model: PreferenceModel | None = None
        self._rows_at_fit = 0
        self._refit_thread: threading.Thread | None = None
        # Bumped by load(): a background refit begun on older data must not land.
        self._generation = 0

    @property
    def num_data(self) -> int:
        return len(self._X)

    def load(self) -> None:
        """Train on every stored answer of the study's condition (at start-up)."""
        rows = study_training_rows(self._database, self.study_id, self.condition)
        with self._lock:
            self._X = [np.asarray(r["features"], dtype=np.float64) for r in rows]
            self._Y = [
                np.array([r[f"pref_{n}"] for n in BEHAVIOUR_COLUMNS], dtype=np.float64)
                for r in rows
            ]
            self._errors = [None] * len(rows)
            self._model = None
            self._rows_at_fit = 0
            self._generation += 1
            self._fit_locked()

    def predict(self, features: NDArray[np.float64]) -> PreferenceEstimate:
        """The mission's :class:`~sim.protocols.PreferenceSource` interface."""
        model = self._model
        if model is None:
            return PreferenceEstimate(mean=DEFAULT, var_f=_UNIFORM_VAR.copy(), var_norm=np.ones(5))
        prediction = model.predict(np.asarray(features, dtype=np.float64)[None, :])
        mean = np.clip(prediction.mean[0], RANGE_LOW, RANGE_HIGH)
        var_f = np.maximum(prediction.var_f[0], 0.0)
        var_norm = var_f / np.maximum(model.prior_var, 1e-12)
        return PreferenceEstimate(mean=Behaviour.from_array(mean), var_f=var_f, var_norm=var_norm)

    def learn(self, features: NDArray[np.float64], preferred: Behaviour) -> float | None:
        """Learn one answered query; returns the error of the prediction it corrected
        (:func:`scaled_error`), or None before the first model."""
        x = np.asarray(features, dtype=np.float64)
        y = preferred.to_array()
        error: float | None = None
        with self._lock:
            if self._model is not None:
                error = scaled_error(self._model.predict(x[None, :]).mean[0], y)
            self._X.append(x)
            self._Y.append(y)
            self._errors.append(error)
            if self._model is None:
                self._fit_locked(error=error)
            else:
                self._model.update(x[None, :], y[None, :])
                self._store_locked("update", {"error_before": error} if error is not None else {})
            due = self._refit_every > 0 and len(self._X) - self._rows_at_fit >= self._refit_every
            if due and self._model is not None and not self.refitting:
                self._refit_thread = threading.Thread(
                    target=self._refit, name=f"refit-{self.study_id}", daemon=True
                )
                self._refit_thread.start()
        return error

    @property
    def refitting(self) -> bool:
        return self._refit_thread is not None and self._refit_thread.is_alive()

    def wait_for_refit(self, timeout_s: float | None = None) -> None:
        thread = self._refit_thread
        if thread is not None:
            thread.join(timeout_s)

    def _fit_locked(self, *, error: float | None = None) -> None:
        model = self._factory()
        if model is None or len(self._X) < int(getattr(model, "min_rows", 2)):
            return
        model.fit(np.stack(self._X), np.stack(self._Y))
        self._model = model
        self._rows_at_fit = len(self._X)
        self._store_locked("fit", {"error_before": error} if error is not None else {})

    def _refit(self) -> None:
        """Fit a fresh model off the lock; swap it in only if it validates."""
        with self._lock:
            X, Y = np.stack(self._X), np.stack(self._Y)
            errors = list(self._errors)
            generation = self._generation
        n = len(X)
        held = max(1, round(HOLDOUT_FRACTION * n))
        online = [e for e in errors[n - held :] if e is not None]
        candidate = self._factory()
        if candidate is None or not online or n - held < int(getattr(candidate, "min_rows", 2)):
            return
        try:
            candidate.fit(X[: n - held], Y[: n - held])
            predicted = candidate.predict(X[n - held :]).mean
        except (ValueError, RuntimeError):
            logger.exception("background refit of %s failed", self.study_id)
            return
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
            add_study_event(self._database, self.study_id, "model_refit_rejected", metrics)
            return
        with self._lock:
            if generation != self._generation:
                return  # the data changed under the refit (a withdrawal)
            # The held-out answers and any that arrived during the refit, learnt online.
            candidate.update(np.stack(self._X[n - held :]), np.stack(self._Y[n - held :]))
            self._model = candidate
            self._rows_at_fit = len(self._X)
            self._store_locked("refit", metrics)

    def _store_locked(
        self, kind: Literal["fit", "update", "refit"], extra: dict[str, float]
    ) -> None:
        assert self._model is not None
        metrics: dict[str, float | str] = {"num_data": float(len(self._X)), **extra}
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "model.pt"
            self._model.save(path)
            params = path.read_bytes()
        add_model_version(
            self._database,
            study_id=self.study_id,
            kind=kind,
            num_data=len(self._X),
            metrics={"condition": self.condition, **metrics},
            params=params,
        )
