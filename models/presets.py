"""The console's ``plba`` model as one preset, and that model behind the evaluation's
:class:`~models.base.PreferenceModel` interface.

:func:`console_hierarchy` builds :class:`~models.hierarchy.HierarchicalPreference`
the way the live study flies it: fixed input weights (the place descriptors
weigh :data:`PLACE_WEIGHT` against the scene indicators' 1), the fixed
population prior until ``learn_after_rows`` answers exist, then
:class:`~models.PreferenceGP` with the logit link of the behaviours as the
population model, and a participant effect with fixed hyperparameters. The
caller gives what depends on the application (the bounds, the prior behaviour,
which input columns are scene indicators), so ``models`` imports nothing of
``app`` or ``sim``.

:class:`HierarchicalPLBA` puts that model into the evaluation protocol of
:mod:`models.research.experiments`: ``fit`` teaches the population the participant's
answers in the source scenes, every ``update`` is an answer of the same person
in the new scene and goes to their participant effect (as a live session's
answers do), and ``predict`` is that person's prediction. Its inputs are the
pool's place features followed by scene indicators, standardised with pool-wide
statistics (:meth:`models.research.experiments.EnvironmentPool.scene_inputs`), as the
console's descriptors are standardised with site-wide ones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._arrays import as_matrix, check_training
from models.base import Prediction
from models.gp import PreferenceGP
from models.hierarchy import (
    PERSON_PRIOR,
    POPULATION_PRIOR,
    HierarchicalPreference,
    KernelSpec,
    LinkModel,
)

Array = NDArray[np.float64]
PLACE_WEIGHT = 0.25
"""Relevance of the place descriptors against the scene indicators (weight 1) in the
fixed kernels: a lengthscale four times as long along them, so predictions vary
little inside a scene and mostly between scene types, and a person's few answers in a
scene move it as a whole rather than in bumps around the places answered
(docs/decisions/answer-margin.md)."""
LEARN_AFTER_ROWS = 40
"""Population answers from which the population model learns its hyperparameters."""
GP_ITERATIONS = 300
"""Adam iterations of the learned population GP's fit."""
_PERSON = "participant"


def input_weights(num_inputs: int, scene_columns: Sequence[int] | slice) -> Array:
    """``(num_inputs,)`` the fixed kernels' input weights: :data:`PLACE_WEIGHT`, and 1
    in ``scene_columns`` (the scene indicators)."""
    weights = np.full(int(num_inputs), PLACE_WEIGHT)
    weights[scene_columns] = 1.0
    return weights


def learned_gp(
    *,
    bounds: ArrayLike,
    output_scale: ArrayLike,
    seed: int = 0,
    iterations: int = GP_ITERATIONS,
    noise_prior_sd: float = 0.1,
    offset_columns: Sequence[int] = (),
    linear_columns: Sequence[int] | None = None,
) -> PreferenceGP:
    """The population GP that learns its hyperparameters (PLBA with the logit link);
    ``offset_columns``: the scene indicators, for its per-scene offset term;
    ``linear_columns``: what its linear parts see (:func:`linear_columns`)."""
    return PreferenceGP(
        seed=seed,
        iterations=iterations,
        noise_prior_sd=noise_prior_sd,
        output_scale=output_scale,
        output_bounds=bounds,
        offset_columns=offset_columns,
        linear_columns=linear_columns,
    )


def linear_columns(num_inputs: int, typical_of: Sequence[tuple[int, int]]) -> list[int] | None:
    """The columns the learned GP's linear mean and linear kernel see: all but the
    places' deviations from their scene's typical values (``None``: all, when there
    are none), so between-scene trends are carried by the typical values and the
    scenes, and a shape inside a scene only by the SE kernel over the deviations."""
    if not typical_of:
        return None
    deviations = {int(c) for c, _ in typical_of}
    return [c for c in range(int(num_inputs)) if c not in deviations]


def console_hierarchy(
    *,
    bounds: ArrayLike,
    prior_mean: ArrayLike,
    weights: ArrayLike,
    output_scale: ArrayLike,
    seed: int = 0,
    make_learned: Callable[[], LinkModel] | None = None,
    population_prior: KernelSpec = POPULATION_PRIOR,
    person_prior: KernelSpec = PERSON_PRIOR,
    learn_after_rows: int = LEARN_AFTER_ROWS,
    iterations: int = GP_ITERATIONS,
    noise_prior_sd: float = 0.1,
    scene_columns: Sequence[int] = (),
    typical_of: Sequence[tuple[int, int]] = (),
) -> HierarchicalPreference:
    """The console's hierarchical model (see the module docstring).

    ``weights``: ``(D,)`` the fixed input weights (:func:`input_weights`);
    ``output_scale``: ``(d,)`` the behaviours' a-priori spread, for the learned GP;
    ``make_learned`` replaces the learned population model (e.g. ridge in the
    ``linear`` condition, with ``population_prior`` its fixed stage);
    ``scene_columns``: the scene indicators (the learned GP's per-scene offset term);
    ``typical_of``: ``(place column, its typical-value column)`` pairs (the model
    sees each place descriptor as its deviation from its scene's typical value).
    """
    linear = linear_columns(len(np.asarray(weights)), typical_of)
    if make_learned is None:

        def make_learned() -> LinkModel:
            return learned_gp(
                bounds=bounds,
                output_scale=output_scale,
                seed=seed,
                iterations=iterations,
                noise_prior_sd=noise_prior_sd,
                offset_columns=scene_columns,
                linear_columns=linear,
            )

    return HierarchicalPreference(
        input_weights=weights,
        bounds=bounds,
        prior_mean=prior_mean,
        population_prior=population_prior,
        person_prior=person_prior,
        make_learned=make_learned,
        learn_after_rows=learn_after_rows,
        deviations=typical_of,
    )


class HierarchicalPLBA:
    """The console's model in the evaluation protocol (see the module docstring).

    Args:
        seed: of the learned population GP.
        bounds: ``(d, 2)`` of the behaviours; ``output_scale``: ``(d,)`` their a-priori
            spread (the uniform one); ``prior_mean``: ``(d,)`` the prior behaviour
            (default: the middle of each range).
        num_scenes: how many of the last input columns are scene indicators.
        typical: the columns before the scene indicators are the place features
            followed by their typical values in the place's scene, as many of each
            (the pool's :meth:`~models.research.experiments.EnvironmentPool.scene_inputs`).
        iterations, noise_prior_sd: of the learned population GP.
    """

    min_rows: ClassVar[int] = 2

    def __init__(
        self,
        *,
        seed: int = 0,
        bounds: ArrayLike,
        output_scale: ArrayLike,
        num_scenes: int,
        typical: bool = False,
        prior_mean: ArrayLike | None = None,
        iterations: int = GP_ITERATIONS,
        noise_prior_sd: float = 0.1,
    ) -> None:
        self.seed = seed
        self.bounds = np.asarray(bounds, dtype=np.float64)
        self.output_scale = np.asarray(output_scale, dtype=np.float64)
        if num_scenes < 1:
            raise ValueError(f"num_scenes must be positive, got {num_scenes}")
        self.num_scenes = int(num_scenes)
        self.typical = bool(typical)
        self.prior_mean = (
            self.bounds.mean(axis=1)
            if prior_mean is None
            else np.asarray(prior_mean, dtype=np.float64)
        )
        self.iterations = int(iterations)
        self.noise_prior_sd = float(noise_prior_sd)
        self._model: HierarchicalPreference | None = None

    def _require(self) -> HierarchicalPreference:
        if self._model is None:
            from models.base import NotFittedError

            raise NotFittedError(f"{type(self).__name__} is not fitted; call fit(X, Y) first")
        return self._model

    def fit(self, X: ArrayLike, Y: ArrayLike, mask: ArrayLike | None = None) -> None:
        """The participant's answers in the source scenes teach the population."""
        Xa, Ya, Ma = check_training(X, Y, mask, min_rows=self.min_rows)
        if not Ma.all():
            raise ValueError("mask: HierarchicalPLBA needs every output observed")
        D = Xa.shape[1]
        if self.num_scenes >= D:
            raise ValueError(f"X has {D} columns, fewer than num_scenes + 1")
        places = D - self.num_scenes
        if self.typical and places % 2:
            raise ValueError(
                f"X has {places} columns before the scenes: with typical, features and "
                "their typical values come in equal numbers"
            )
        num_typical = places // 2 if self.typical else 0
        model = console_hierarchy(
            bounds=self.bounds,
            prior_mean=self.prior_mean,
            weights=input_weights(D, slice(D - self.num_scenes, D)),
            output_scale=self.output_scale,
            seed=self.seed,
            iterations=self.iterations,
            noise_prior_sd=self.noise_prior_sd,
            scene_columns=range(places, D),
            typical_of=[(j, places - num_typical + j) for j in range(num_typical)],
        )
        model.add_population(Xa, Ya)
        self._model = model

    def update(self, X_new: ArrayLike, Y_new: ArrayLike, mask: ArrayLike | None = None) -> None:
        """Answers of the same person in the new scene: their participant effect."""
        model = self._require()
        Xa = as_matrix(X_new, "X_new")
        Ya = as_matrix(Y_new, "Y_new", cols=model.num_outputs)
        if mask is not None and not np.asarray(mask, dtype=bool).all():
            raise ValueError("mask: HierarchicalPLBA needs every output observed")
        for x, y in zip(Xa, Ya, strict=True):
            model.add_answer(_PERSON, x, y)

    def predict(self, X: ArrayLike) -> Prediction:
        """Mean, var_f, var_y ``(n, d)`` in raw units for the participant at ``X (n, D)``."""
        pred = self._require().predict(X, _PERSON)
        return Prediction(mean=pred.mean, var_f=pred.var_f, var_y=pred.var_y)

    @property
    def prior_var(self) -> Array:
        out: Array = self.output_scale**2
        return out

    def save(self, path: Path | str) -> None:  # pragma: no cover - not needed by the protocol
        raise NotImplementedError("HierarchicalPLBA is an evaluation wrapper; it is not saved")
