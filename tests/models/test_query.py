"""QueryPolicy: threshold, minimum interval, budget and calibration."""

from __future__ import annotations

import numpy as np
import pytest

from models import LinearPreference, QueryPolicy, calibrate
from tests.models.conftest import make_problem


def test_threshold_interval_and_budget() -> None:
    policy = QueryPolicy(threshold=0.5, min_interval_s=10.0, budget=2)
    low, high = np.full(5, 0.1), np.array([0.1, 0.1, 0.9, 0.1, 0.1])
    assert not policy.should_ask(low, now_s=0.0)
    assert policy.should_ask(high, now_s=0.0)
    policy.record_ask(0.0)
    assert policy.asked == 1
    assert not policy.should_ask(high, now_s=9.9)  # too soon
    assert policy.should_ask(high, now_s=10.0)
    policy.record_ask(10.0)
    assert policy.asked == 2
    assert not policy.should_ask(high, now_s=1000.0)  # budget spent
    assert policy.remaining == 0


def test_zero_budget_never_asks() -> None:
    policy = QueryPolicy(threshold=0.1, min_interval_s=0.0, budget=0)
    assert not policy.should_ask(np.ones(5), now_s=0.0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"threshold": float("nan"), "min_interval_s": 1.0, "budget": 1}, "threshold"),
        ({"threshold": 0.5, "min_interval_s": -1.0, "budget": 1}, "min_interval_s"),
        ({"threshold": 0.5, "min_interval_s": 1.0, "budget": -1}, "budget"),
    ],
)
def test_bad_policy_arguments(kwargs: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        QueryPolicy(**kwargs)  # type: ignore[arg-type]


def test_bad_var_norm() -> None:
    policy = QueryPolicy(threshold=0.5, min_interval_s=1.0, budget=3)
    with pytest.raises(ValueError, match="var_norm"):
        policy.should_ask(np.array([np.nan, 0.1]), now_s=0.0)
    with pytest.raises(ValueError, match="var_norm"):
        policy.should_ask(np.ones((2, 2)), now_s=0.0)


def test_calibrate_is_a_quantile_of_in_distribution_variance() -> None:
    X, Y, _, _ = make_problem(120, seed=3)
    model = LinearPreference()
    model.fit(X, Y)
    threshold = calibrate(model, X, quantile=0.9)
    assert QueryPolicy.calibrate(model, X, quantile=0.9) == threshold
    worst = (model.predict(X).var_f / model.prior_var).max(1)
    assert np.mean(worst > threshold) == pytest.approx(0.1, abs=0.02)
    far = X * 10.0
    assert np.all((model.predict(far).var_f / model.prior_var).max(1) > threshold)
    with pytest.raises(ValueError, match="quantile"):
        calibrate(model, X, quantile=1.5)
