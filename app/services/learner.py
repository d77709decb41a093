"""A study's preference learner: the model shared by the study's sessions.

It adapts a :class:`models.PreferenceModel` to the mission's
:class:`sim.protocols.PreferenceSource`, learns from every answered query
(online update, warm-started) and stores each new version in the database.
"""

from __future__ import annotations

import logging
import tempfile
import threading
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from db import Database
from db.learning import add_model_version, study_training_rows
from db.records import BEHAVIOUR_COLUMNS
from models import LinearPreference, PreferenceGP
from models.base import PreferenceModel
from sim.behaviour import DEFAULT, RANGE_HIGH, RANGE_LOW, Behaviour
from sim.protocols import PreferenceEstimate

logger = logging.getLogger(__name__)

ModelKind = Literal["plba", "linear", "fixed"]

# Before any feedback the prediction is the range's midpoint region with the
# variance of a uniform prior over the range: (high - low)^2 / 12.
_UNIFORM_VAR = (RANGE_HIGH - RANGE_LOW) ** 2 / 12.0


def _new_model(kind: ModelKind, seed: int) -> PreferenceModel | None:
    if kind == "plba":
        return PreferenceGP(seed=seed)
    if kind == "linear":
        return LinearPreference(seed=seed)
    return None


def _min_rows(model: PreferenceModel) -> int:
    return int(getattr(model, "min_rows", 2))


class StudyLearner:
    """The preference model of one study and condition.

    Args:
        database: where feedback is read from and model versions are written.
        study_id: the study.
        kind: ``"plba"`` (the heteroscedastic GP), ``"linear"`` (ridge baseline) or
            ``"fixed"`` (never learns: always the default behaviour).
        seed: model seed.
    """

    def __init__(self, database: Database, study_id: str, kind: ModelKind, *, seed: int = 0):
        self._database = database
        self.study_id = study_id
        self.kind = kind
        self._seed = seed
        self._lock = threading.Lock()
        self._X: list[NDArray[np.float64]] = []
        self._Y: list[NDArray[np.float64]] = []
        self._model: PreferenceModel | None = None

    @property
    def num_data(self) -> int:
        return len(self._X)

    def load(self) -> None:
        """Train on every stored feedback row of the study (at start-up)."""
        rows = study_training_rows(self._database, self.study_id)
        with self._lock:
            self._X = [np.asarray(r["features"], dtype=np.float64) for r in rows]
            self._Y = [
                np.array([r[f"pref_{n}"] for n in BEHAVIOUR_COLUMNS], dtype=np.float64)
                for r in rows
            ]
            self._refit_locked(kind="fit")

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
        """Learn one answered query; returns the error of the prediction it corrected.

        The error is the mean squared difference over behaviours, each scaled by its
        range (what the learning curve shows), or None before the first model.
        """
        x = np.asarray(features, dtype=np.float64)
        y = preferred.to_array()
        error: float | None = None
        with self._lock:
            if self._model is not None:
                before = self._model.predict(x[None, :]).mean[0]
                error = float(np.mean(((before - y) / (RANGE_HIGH - RANGE_LOW)) ** 2))
            self._X.append(x)
            self._Y.append(y)
            if self._model is not None:
                self._model.update(x[None, :], y[None, :])
                self._store_locked("update", error)
            else:
                self._refit_locked(kind="fit", error=error)
        return error

    def _refit_locked(self, *, kind: Literal["fit", "update"], error: float | None = None) -> None:
        model = _new_model(self.kind, self._seed)
        if model is None or len(self._X) < _min_rows(model):
            return
        model.fit(np.stack(self._X), np.stack(self._Y))
        self._model = model
        self._store_locked(kind, error)

    def _store_locked(self, kind: Literal["fit", "update"], error: float | None) -> None:
        assert self._model is not None
        metrics: dict[str, float] = {"num_data": float(len(self._X))}
        if error is not None:
            metrics["error_before"] = error
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "model.pt"
            self._model.save(path)
            params = path.read_bytes()
        add_model_version(
            self._database,
            study_id=self.study_id,
            kind=kind,
            num_data=len(self._X),
            metrics=metrics,
            params=params,
        )
