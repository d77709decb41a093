"""The descriptor dataset written for ``models.research.evaluate --dataset``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.dataset import main, sample_features
from sim.descriptors import DESCRIPTOR_NAMES
from sim.features import FEATURE_MEANINGS, FEATURE_NAMES, FEATURE_UNITS
from sim.site import SCENE_TYPES

pytestmark = pytest.mark.fast


def test_cli_writes_the_agreed_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "features.npz"
    assert main(["--out", str(out), "--samples-per-env", "3", "--seed", "4"]) == 0
    assert str(out) in capsys.readouterr().out
    data = np.load(out)
    assert data["X"].dtype == np.float64 and data["X"].shape == (24, len(DESCRIPTOR_NAMES))
    assert np.all(np.isfinite(data["X"]))
    assert data["scene"].shape == (24,) and set(data["scene"].tolist()) == set(SCENE_TYPES)
    assert data["feature_names"].tolist() == list(DESCRIPTOR_NAMES)
    assert data["swarm_features"].shape == (24, len(FEATURE_NAMES))


def test_same_seed_same_features() -> None:
    a = sample_features(samples_per_env=2, seed=9)
    b = sample_features(samples_per_env=2, seed=9)
    np.testing.assert_array_equal(a["X"], b["X"])


def test_scenes_differ_in_their_features() -> None:
    data = sample_features(samples_per_env=12, seed=1)
    X, scene = data["X"], data["scene"]
    trees = DESCRIPTOR_NAMES.index("tree_frac_60m")
    water = DESCRIPTOR_NAMES.index("open_water_frac_60m")
    assert X[scene == "forest", trees].mean() > X[scene == "lake", trees].mean() + 1.0
    assert X[scene == "lake", water].mean() > X[scene == "city_block", water].mean() + 1.0


def test_every_feature_has_a_unit_and_meaning() -> None:
    assert 16 <= len(FEATURE_NAMES) <= 32 and len(set(FEATURE_NAMES)) == len(FEATURE_NAMES)
    assert set(FEATURE_UNITS) == set(FEATURE_NAMES) == set(FEATURE_MEANINGS)


def test_bad_arguments() -> None:
    with pytest.raises(SystemExit):
        main(["--out", "x.npz", "--samples-per-env", "0"])
    with pytest.raises(ValueError):
        sample_features(samples_per_env=0, seed=0)
