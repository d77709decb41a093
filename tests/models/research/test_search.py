"""The evaluation's methods and their hyperparameter grids."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from models import LinearPreference, PreferenceGP
from models.presets import HierarchicalPLBA
from models.research.naive import PopulationPrior, SceneMean
from models.research.neural import NeuralPreference
from models.research.search import GRID_SIZE, KINDS, Spec, defaults, describe, grids

pytestmark = pytest.mark.fast


def test_every_tuned_method_gets_the_same_budget_and_the_defaults_are_in_it() -> None:
    grid = grids(300, 500)
    tuned = {m: g for m, g in grid.items() if len(g) > 1}
    assert set(tuned) == {"plba", "linear_link", "linear", "nn"}
    assert all(len(g) == GRID_SIZE for g in tuned.values())
    assert all(len(set(g)) == GRID_SIZE for g in tuned.values())
    assert len(grid["scene_mean"]) == len(grid["population_prior"]) == 1
    assert Spec("plba", (("iterations", 300), ("noise_prior_sd", 0.1))) in grid["plba"]
    assert Spec("linear", (("alpha", 1.0),)) in grid["linear"]
    assert Spec("nn", (("hidden", 64), ("iterations", 500))) in grid["nn"]
    assert describe(grid)["linear"] == ["alpha=0.1", "alpha=1", "alpha=10", "alpha=100"]
    assert min(s.kwargs["iterations"] for s in grids(1, 1)["plba"]) == 1


def test_specs_build_fresh_models_and_pickle() -> None:
    built = {kind: spec(0) for kind, spec in defaults(5, 5).items()}
    assert set(built) == set(KINDS)
    assert isinstance(built["plba"], HierarchicalPLBA) and built["plba"].iterations == 5
    assert defaults(5, 5)["plba"].scene_inputs and not defaults(5, 5)["plba_gp"].scene_inputs
    assert isinstance(built["plba_gp"], PreferenceGP) and built["plba_gp"].config["output_bounds"]
    assert isinstance(built["plba_no_link"], PreferenceGP)
    assert built["plba_no_link"].config["output_bounds"] is None
    assert isinstance(built["linear_link"], LinearPreference)
    assert isinstance(built["nn"], NeuralPreference)
    assert isinstance(built["scene_mean"], SceneMean)
    assert type(built["population_prior"]) is PopulationPrior
    spec = Spec("linear_link", (("alpha", 10.0),))
    assert pickle.loads(pickle.dumps(spec)) == spec
    model = spec(1)
    assert isinstance(model, LinearPreference) and model.alpha == 10.0
    rng = np.random.default_rng(0)
    model.fit(rng.normal(size=(6, 2)), rng.uniform(5.0, 6.0, size=(6, 5)) * [1, 2, 1, 1, 0.1])
    assert spec.with_kind("linear").kind == "linear" and spec.label() == "alpha=10"
    with pytest.raises(ValueError, match="kind"):
        Spec("svm")
