"""The paper's evaluation protocol (§IV-B, Fig. 5 and 6) as plain functions.

An *environment pool* holds places (features ``X``, scene label, descriptors
``z``); a simulated participant answers at those places. For one participant
and one unseen target scene a method is trained on the participant's answers
in the other scenes, then updated one answer at a time in the target scene;
after each update its L2 loss is measured on held-out target places against
the participant's noiseless preference, in standardised output units (each
output divided by its population standard deviation, averaged over outputs).

Hyperparameters are chosen without the target scene: :func:`validation_split`
holds out source scenes as pseudo-targets (the model is fitted on the remaining
sources and adapted in the held-out one, the same protocol), answered by
validation participants who are not evaluated, and :func:`select` keeps the
configuration with the lowest mean validation loss. Every method is scored on
the same split (same scenes, people, rows and answers).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from models.base import PreferenceModel
from models.environments import (
    FEATURE_NAMES,
    SCENES,
    descriptors_from_features,
    features_from_descriptors,
    sample_descriptors,
)
from models.participants import Participant, Population

Array = NDArray[np.float64]
ModelFactory = Callable[[int], PreferenceModel]
"""Builds a fresh, unfitted model from a seed. A factory whose ``scene_inputs``
attribute is true gets :meth:`EnvironmentPool.scene_inputs` (the features and
the scene identity) instead of the raw features."""


@dataclass(frozen=True)
class EnvironmentPool:
    """Places to fly over.

    Attributes:
        X: ``(n, D)`` raw features; ``scene``: ``(n,)`` scene labels;
        z: ``(n, 6)`` descriptors the participants' preferences depend on;
        feature_names: ``(D,)``.
    """

    X: Array
    scene: NDArray[np.str_]
    z: Array
    feature_names: tuple[str, ...]

    def rows(self, scene: str) -> NDArray[np.int64]:
        return np.flatnonzero(self.scene == scene)

    @property
    def scenes(self) -> tuple[str, ...]:
        return tuple(s for s in SCENES if np.any(self.scene == s))

    def scene_inputs(self) -> Array:
        """``(n, 2D + S)`` the features, their typical values in the place's scene (the
        mean over the pool's places of that scene), and one indicator per scene of
        :data:`~models.environments.SCENES`. Features and indicators are standardised
        with the pool's statistics, the typical values with their feature's (the
        console's descriptors and their scene-typical values likewise with site-wide
        ones, :mod:`sim.descriptors`). Only the places enter, never an answer, so a
        target scene's places standardise like everyone else's."""
        onehot = (self.scene[:, None] == np.array(SCENES)[None, :]).astype(np.float64)
        Z = np.concatenate([self.X, onehot], axis=1)
        sd = Z.std(axis=0)
        out: Array = (Z - Z.mean(axis=0)) / np.where(sd > 1e-12, sd, 1.0)
        D = self.X.shape[1]
        typical = np.zeros((out.shape[0], D))
        for s in np.unique(self.scene):
            rows = self.scene == s
            typical[rows] = out[rows, :D].mean(axis=0)
        return np.concatenate([out[:, :D], typical, out[:, D:]], axis=1)


def synthetic_pool(per_scene: int, seed: int) -> EnvironmentPool:
    """``per_scene`` places in each of the eight archetypes (features from the generator)."""
    rng = np.random.default_rng(seed)
    z = np.concatenate([sample_descriptors(s, per_scene, rng) for s in SCENES])
    scene = np.repeat(np.array(SCENES), per_scene)
    return EnvironmentPool(features_from_descriptors(z, rng), scene, z, FEATURE_NAMES)


def load_pool(path: Path) -> EnvironmentPool:
    """A pool from ``python -m sim.dataset``: ``.npz`` with ``X``, ``scene``, ``feature_names``."""
    with np.load(path, allow_pickle=False) as data:
        for key in ("X", "scene"):
            if key not in data:
                raise ValueError(f"dataset {path} lacks the array {key!r}")
        X = np.asarray(data["X"], dtype=np.float64)
        scene = np.asarray(data["scene"]).astype(str)
        names = (
            tuple(str(n) for n in data["feature_names"])
            if "feature_names" in data
            else tuple(f"x{i}" for i in range(X.shape[1]))
        )
    if X.ndim != 2 or scene.shape != (X.shape[0],):
        raise ValueError(f"dataset {path}: X must be (n, D) and scene (n,)")
    keep = np.isin(scene, SCENES) & np.all(np.isfinite(X), axis=1)
    if keep.sum() < 2 * len(SCENES):
        raise ValueError(f"dataset {path} has too few finite rows in known scenes")
    X, scene = X[keep], scene[keep]
    return EnvironmentPool(X, scene, descriptors_from_features(X, scene), names)


def scene_similarity(pool: EnvironmentPool) -> Array:
    """``(S, S)`` similarity in (0, 1] of scene mean standardised features (RBF, median scale)."""
    sd = pool.X.std(axis=0)
    xs = (pool.X - pool.X.mean(axis=0)) / np.where(sd > 1e-12, sd, 1.0)
    centres = np.stack([xs[pool.rows(s)].mean(axis=0) for s in pool.scenes])
    sq = ((centres[:, None, :] - centres[None, :, :]) ** 2).sum(-1)
    scale = np.median(sq[np.triu_indices(len(centres), 1)])
    out: Array = np.exp(-sq / max(scale, 1e-12))
    return out


def population_sd(population: Population, pool: EnvironmentPool) -> Array:
    """``(5,)`` population standard deviation of the noiseless preference over the pool."""
    truth = np.concatenate([p.preference_at(pool.z) for p in population])
    out: Array = truth.std(axis=0)
    return out


def l2_loss(pred: Array, truth: Array, pop_sd: Array) -> float:
    """Mean over rows and outputs of the squared error in population-sd units."""
    return float(np.mean(((pred - truth) / pop_sd) ** 2))


@dataclass(frozen=True)
class Protocol:
    """Sizes of one adaptation run.

    Attributes:
        train_per_scene: answers per source scene; ``test``: held-out target places;
        updates: single-answer updates in the target scene.
    """

    train_per_scene: int = 20
    test: int = 40
    updates: int = 10


def adaptation_curve(
    factory: ModelFactory,
    participant: Participant,
    pool: EnvironmentPool,
    sources: Sequence[str],
    target: str,
    protocol: Protocol,
    pop_sd: Array,
    seed: int,
) -> Array:
    """``(updates + 1,)`` target-scene L2 loss after 0 … ``updates`` updates.

    A factory with ``scene_inputs`` (see :data:`ModelFactory`) sees which scene a
    place is in; the target scene's indicator is never set in its training rows.
    """
    X = pool.scene_inputs() if getattr(factory, "scene_inputs", False) else pool.X
    rng = np.random.default_rng(seed)
    train = np.concatenate(
        [rng.choice(pool.rows(s), protocol.train_per_scene, replace=False) for s in sources]
    )
    target_rows = rng.permutation(pool.rows(target))
    upd, test = target_rows[: protocol.updates], target_rows[protocol.updates :][: protocol.test]
    model = factory(seed)
    model.fit(X[train], participant.answer_at(pool.z[train], rng))
    truth = participant.preference_at(pool.z[test])
    losses = [l2_loss(model.predict(X[test]).mean, truth, pop_sd)]
    for row in upd:
        model.update(X[row : row + 1], participant.answer_at(pool.z[row : row + 1], rng))
        losses.append(l2_loss(model.predict(X[test]).mean, truth, pop_sd))
    return np.asarray(losses)


@dataclass(frozen=True)
class ValidationRun:
    """One pseudo-target run inside the source scenes.

    Attributes:
        participant: index of a validation participant in the population;
        scene: the held-out source scene adapted to; sources: the scenes fitted on
        (the other sources); seed: of the run's rows and answers.
    """

    participant: int
    scene: str
    sources: tuple[str, ...]
    seed: int


def validation_split(
    sources: Sequence[str], participants: Sequence[int], runs: int, seed: int
) -> list[ValidationRun]:
    """``runs`` validation runs over distinct held-out ``sources`` (repeating if fewer).

    Run ``j`` is answered by ``participants[j % len(participants)]``; the target
    scene is not among ``sources``, so nothing here sees it.
    """
    if runs < 1 or not participants or len(sources) < 2:
        raise ValueError("need runs >= 1, a validation participant and two source scenes")
    rng = np.random.default_rng([seed, 17])
    order = rng.permutation(len(sources))
    out = []
    for j in range(runs):
        held = sources[int(order[j % len(sources)])]
        rest = tuple(x for x in sources if x != held)
        out.append(ValidationRun(participants[j % len(participants)], held, rest, seed + 7 * j))
    return out


def validation_score(curve: Array) -> float:
    """A configuration's score on one validation run: its mean loss over 0 … U updates."""
    return float(np.mean(curve))


def select(scores: Sequence[Sequence[float]]) -> int:
    """Index of the configuration with the lowest mean score (the first among ties).

    ``scores[c][j]`` is configuration ``c``'s score on validation run ``j``; a
    configuration with a non-finite score is never chosen unless all are.
    """
    means = np.array([np.mean(s) if len(s) else np.inf for s in scores], dtype=np.float64)
    means = np.where(np.isfinite(means), means, np.inf)
    return int(np.argmin(means))


def mean_and_interval(curves: Array) -> tuple[Array, Array, Array]:
    """Mean and a normal-approximation 95 % interval over the first axis of ``curves``."""
    mean = curves.mean(axis=0)
    half = 1.96 * curves.std(axis=0, ddof=1) / np.sqrt(curves.shape[0]) if len(curves) > 1 else 0
    return mean, mean - half, mean + half
