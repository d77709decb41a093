"""QueryPolicy: threshold, minimum interval, budget, segment entry and calibration."""

from __future__ import annotations

import numpy as np
import pytest

from models import QueryPolicy, calibrate_threshold

pytestmark = pytest.mark.fast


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


def test_bad_uncertainty() -> None:
    policy = QueryPolicy(threshold=0.5, min_interval_s=1.0, budget=3)
    with pytest.raises(ValueError, match="uncertainty"):
        policy.should_ask(np.array([np.nan, 0.1]), now_s=0.0)
    with pytest.raises(ValueError, match="uncertainty"):
        policy.should_ask(np.ones((2, 2)), now_s=0.0)
    with pytest.raises(ValueError, match="entry_window_s"):
        QueryPolicy(threshold=0.5, min_interval_s=1.0, budget=3, entry_window_s=0.0)


def test_asks_only_on_entering_a_segment() -> None:
    policy = QueryPolicy(threshold=0.5, min_interval_s=0.0, budget=5, entry_window_s=5.0)
    high = np.ones(5)
    assert policy.should_ask(high, now_s=104.0, segment_start_s=100.0)
    assert not policy.should_ask(high, now_s=106.0, segment_start_s=100.0)


def test_restore_continues_the_budget() -> None:
    policy = QueryPolicy(threshold=0.5, min_interval_s=10.0, budget=3)
    policy.restore(3, 50.0)
    assert policy.remaining == 0 and not policy.should_ask(np.ones(5), now_s=100.0)


def test_calibration_bisects_to_the_target_rate() -> None:
    """A rate that falls with the threshold: the bisection finds where it meets the target."""
    calls: list[float] = []

    def rate(threshold: float) -> float:
        calls.append(threshold)
        return 12.0 * (1.0 - threshold / 1.8)

    threshold, got = calibrate_threshold(rate, 6.0, iterations=10)
    assert abs(got - 6.0) < 0.05 and abs(threshold - 0.9) < 0.01
    assert len(calls) == 10
    with pytest.raises(ValueError, match="target"):
        calibrate_threshold(rate, 0.0)


def test_a_schedule_asks_once_per_scheduled_time() -> None:
    """A yoked session: the k-th question at the first chance after the k-th time,
    whatever the uncertainty, the interval or the segment entry."""
    policy = QueryPolicy(
        threshold=0.5, min_interval_s=100.0, budget=5, entry_window_s=1.0, schedule=(20.0, 7.0)
    )
    assert not policy.should_ask(np.ones(5), now_s=6.0)
    assert policy.should_ask(np.zeros(5), now_s=7.5, segment_start_s=0.0)
    policy.record_ask(7.5)
    assert not policy.should_ask(np.ones(5), now_s=19.0)
    assert policy.should_ask(np.zeros(5), now_s=25.0)
    policy.record_ask(25.0)
    assert not policy.should_ask(np.ones(5), now_s=500.0)
