"""The learned GP's scene terms: a per-scene offset in the kernel, linear parts over some
columns only, and a hierarchy that sees place descriptors as deviations from their
scene's typical values."""

from __future__ import annotations

import numpy as np
import pytest

from models.base import behaviour_bounds
from models.gp import PreferenceGP
from models.hierarchy import HierarchicalPreference
from models.kernels import SEPlusLinearKernel
from models.presets import linear_columns

pytestmark = pytest.mark.fast


def _scene_data(n: int = 80, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Two place columns, then three scene indicators; the answer is a step per scene."""
    rng = np.random.default_rng(seed)
    scene = rng.integers(0, 3, n)
    X = np.c_[rng.normal(size=(n, 2)), np.eye(3)[scene]]
    Y = np.c_[np.array([-1.0, 0.0, 1.5])[scene], 0.3 * X[:, 0]] + 0.05 * rng.normal(size=(n, 2))
    return X, Y


@pytest.mark.slow  # three GP fits with scene terms: 23 s on a loaded 2-core machine
@pytest.mark.parametrize(
    "kwargs",
    [
        {"offset_columns": (2, 3, 4)},
        {"offset_columns": (2, 3, 4), "linear_columns": (1, 2, 3, 4)},
        {"linear_kernel": False, "offset_columns": (2, 3, 4)},
    ],
)
def test_the_cached_predictor_has_the_scene_terms(kwargs: dict[str, object]) -> None:
    X, Y = _scene_data()
    model = PreferenceGP(iterations=40, seed=1, **kwargs)  # type: ignore[arg-type]
    model.fit(X, Y)
    Xq = _scene_data(12, seed=5)[0]
    fast, ref = model.predict(Xq), model.predict_gpytorch(Xq)
    np.testing.assert_allclose(fast.mean, ref.mean, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(fast.var_f, ref.var_f, rtol=1e-6, atol=1e-9)


def test_the_offset_term_is_learned_and_the_linear_parts_skip_other_columns() -> None:
    X, Y = _scene_data()
    model = PreferenceGP(iterations=60, seed=0, offset_columns=(2, 3, 4), linear_columns=(1,))
    model.fit(X, Y)
    kern = model._latents.covar_module  # type: ignore[union-attr]
    assert kern.offset and (kern.offset_var.detach().numpy() > 0).all()
    column_var = kern.column_var().detach().numpy()
    assert (column_var[:, 0] == 0).all()  # neither linear nor offset: SE only
    np.testing.assert_allclose(column_var[:, 1], kern.variance.detach().numpy())
    np.testing.assert_allclose(
        column_var[:, 2:], kern.offset_var.detach().numpy()[:, None].repeat(3, 1)
    )
    # the linear mean ignores column 0: moving it far changes only the SE part, which
    # vanishes far from every inducing point
    far = np.array([[50.0, 0.0, 1.0, 0.0, 0.0], [-50.0, 0.0, 1.0, 0.0, 0.0]])
    mean = model.predict(far).mean
    np.testing.assert_allclose(mean[0], mean[1], atol=1e-9)


def test_bad_columns_are_refused_by_name() -> None:
    import torch

    with pytest.raises(ValueError, match="offset_columns"):
        SEPlusLinearKernel(
            num_features=3, batch_shape=torch.Size([1]), linear=True, offset_columns=(3,)
        )
    with pytest.raises(ValueError, match="linear_columns"):
        SEPlusLinearKernel(
            num_features=3, batch_shape=torch.Size([1]), linear=True, linear_columns=(-1,)
        )


def test_deviations_replace_a_column_by_its_difference_to_the_typical_one() -> None:
    bounds = behaviour_bounds()[:2]
    kwargs = {"bounds": bounds, "prior_mean": bounds.mean(axis=1), "learn_after_rows": 200}
    plain = HierarchicalPreference(**kwargs)  # type: ignore[arg-type]
    centred = HierarchicalPreference(deviations=[(0, 1)], **kwargs)  # type: ignore[arg-type]
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 3))
    Y = bounds[:, 0] + (bounds[:, 1] - bounds[:, 0]) * rng.uniform(0.1, 0.9, size=(30, 2))
    plain.add_population(np.c_[X[:, 0] - X[:, 1], X[:, 1:]], Y)
    centred.add_population(X, Y)
    Xq = rng.normal(size=(4, 3))
    np.testing.assert_allclose(
        centred.predict(Xq).mean, plain.predict(np.c_[Xq[:, 0] - Xq[:, 1], Xq[:, 1:]]).mean
    )
    assert X[0, 0] != 0.0  # the caller's array is left as it was
    with pytest.raises(ValueError, match="deviations"):
        HierarchicalPreference(deviations=[(1, 1)], **kwargs)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="deviations"):
        HierarchicalPreference(deviations=[(0, 5)], **kwargs).predict(Xq)  # type: ignore[arg-type]


def test_the_linear_columns_leave_out_the_deviations() -> None:
    assert linear_columns(5, ()) is None
    assert linear_columns(5, [(0, 2), (1, 3)]) == [2, 3, 4]


def test_the_one_point_path_applies_the_deviations_and_weights_as_the_general_one() -> None:
    bounds = behaviour_bounds()[:2]
    model = HierarchicalPreference(
        bounds=bounds,
        prior_mean=bounds.mean(axis=1),
        learn_after_rows=200,
        deviations=[(0, 2), (1, 3)],
        input_weights=[0.25, 0.25, 0.25, 0.25, 1.0],
    )
    rng = np.random.default_rng(1)
    X = rng.normal(size=(20, 5))
    Y = bounds[:, 0] + (bounds[:, 1] - bounds[:, 0]) * rng.uniform(0.1, 0.9, size=(20, 2))
    model.add_population(X[:15], Y[:15])
    for i in range(15, 20):
        model.add_answer("p", X[i], Y[i])
    x = rng.normal(size=(1, 5))
    one = model.predict(x, "p")
    general = model._predict_general(model._inputs(x), "p")
    np.testing.assert_allclose(one.mean, general.mean, rtol=1e-12)
    np.testing.assert_allclose(one.var_f, general.var_f, rtol=1e-9)
    with pytest.raises(ValueError, match="deviations"):
        HierarchicalPreference(
            bounds=bounds,
            prior_mean=bounds.mean(axis=1),
            deviations=[(0, 7)],
            input_weights=[1.0] * 5,
        )
