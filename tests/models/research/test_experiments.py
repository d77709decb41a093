"""The evaluation protocol: pools, dataset loading, similarity, adaptation curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from models import LinearPreference
from models.environments import SCENES
from models.participants import Population
from models.research.experiments import (
    Protocol,
    adaptation_curve,
    l2_loss,
    load_pool,
    population_sd,
    scene_similarity,
    select,
    synthetic_pool,
    validation_score,
    validation_split,
)

pytestmark = pytest.mark.fast


def test_synthetic_pool_and_similarity() -> None:
    pool = synthetic_pool(30, seed=0)
    assert pool.X.shape == (240, 16) and pool.z.shape == (240, 6)
    assert pool.scenes == SCENES
    sim = scene_similarity(pool)
    assert sim.shape == (8, 8)
    np.testing.assert_allclose(np.diag(sim), 1.0)
    np.testing.assert_allclose(sim, sim.T)
    i = {s: k for k, s in enumerate(SCENES)}
    # The archetype table makes the park more like the county than like a narrow street.
    assert sim[i["park"], i["county"]] > sim[i["park"], i["narrow_street"]]


def test_load_pool_reads_sim_dataset_format(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    scenes = np.repeat(np.array(SCENES), 10)
    X = rng.normal(size=(80, 7)) + np.repeat(np.arange(8), 10)[:, None]
    path = tmp_path / "ds.npz"
    np.savez(path, X=X, scene=scenes, feature_names=np.array([f"f{i}" for i in range(7)]))
    pool = load_pool(path)
    assert pool.X.shape == (80, 7) and pool.feature_names[0] == "f0"
    assert np.all((pool.z >= 0) & (pool.z <= 1))
    np.savez(tmp_path / "bad.npz", X=X)
    with pytest.raises(ValueError, match="scene"):
        load_pool(tmp_path / "bad.npz")


def test_adaptation_curve_of_ridge_improves_with_updates() -> None:
    pool = synthetic_pool(40, seed=1)
    pop = Population.sample(size=3, seed=0, variant="simple")
    sd = population_sd(pop, pool)
    proto = Protocol(train_per_scene=10, test=20, updates=5)
    sources = [s for s in SCENES if s != "lake"]
    curve = adaptation_curve(
        lambda seed: LinearPreference(seed=seed), pop[0], pool, sources, "lake", proto, sd, 0
    )
    assert curve.shape == (6,)
    assert curve[-1] < curve[0]
    assert l2_loss(np.ones((2, 5)), np.ones((2, 5)), sd) == 0.0


def test_validation_split_stays_inside_the_sources() -> None:
    sources = tuple(s for s in SCENES if s != "park")
    runs = validation_split(sources, [10, 11], 3, seed=4)
    assert [r.participant for r in runs] == [10, 11, 10]
    assert len({r.scene for r in runs}) == 3
    for r in runs:
        assert "park" not in r.sources and r.scene != "park"
        assert r.scene in sources and r.scene not in r.sources
        assert set(r.sources) | {r.scene} == set(sources)
    assert validation_split(sources, [10, 11], 3, seed=4) == runs
    assert len({r.seed for r in runs}) == 3
    with pytest.raises(ValueError):
        validation_split(("lake",), [0], 1, seed=0)


def test_select_takes_the_lowest_mean_validation_score() -> None:
    assert select([[0.3, 0.1], [0.1, 0.2], [0.2, 0.2]]) == 1
    assert select([[float("nan")], [0.5]]) == 1
    assert select([[0.2], [0.2]]) == 0
    assert validation_score(np.array([0.3, 0.1, 0.2])) == pytest.approx(0.2)
