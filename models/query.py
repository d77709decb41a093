"""Active query policy (paper Algorithm 1, docs/method.md §4).

Ask a person for guidance when the epistemic uncertainty of any behaviour
exceeds a threshold, on one scale for every model: the epistemic sd in the
behaviour's logit link space over that of a preference uniform over its range
(:func:`models.hierarchy.uncertainty`; about 1 for the prior, 0 for
certainty). Aleatoric noise never raises a query. Questions respect a minimum
interval and a per-session budget, and are raised only on entering a scene
segment (within ``entry_window_s`` of it), because an answer is flown for the
rest of its segment (and at least the study's ``answer_hold_min_s``, which the
mission holds, as it holds back questions within ``query_gap_after_answer_s`` of an
answer).

The threshold is calibrated, not guessed: :func:`calibrate_threshold` bisects
it until simulated participants get a target number of questions per session
(``python -m app.closed_loop --calibrate`` runs it through the console's own
code).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

MAX_UNCERTAINTY = math.sqrt(3.0)
"""The largest value of the uncertainty scale (a spread over the whole range)."""


class QueryPolicy:
    """When to ask for guidance, per session.

    Args:
        threshold: uncertainty (0 … √3, 1 = the prior) above which a behaviour
            counts as uncertain.
        min_interval_s: fewest seconds between two questions.
        budget: most questions per session.
        entry_window_s: ask only within this many seconds of entering a scene
            segment (``None``: anywhere in a segment).
        schedule: a yoked session's schedule: the times (seconds, the caller's clock)
            its partner was asked at; the k-th question is raised at the first chance
            at or after the k-th time, whatever the uncertainty and the segment entry
            (``None``: the uncertainty decides).
    """

    def __init__(
        self,
        *,
        threshold: float,
        min_interval_s: float,
        budget: int,
        entry_window_s: float | None = None,
        schedule: tuple[float, ...] | None = None,
    ) -> None:
        if not math.isfinite(threshold) or threshold <= 0:
            raise ValueError(f"threshold must be finite and positive, got {threshold!r}")
        if not math.isfinite(min_interval_s) or min_interval_s < 0:
            raise ValueError(f"min_interval_s must be finite and >= 0, got {min_interval_s!r}")
        if int(budget) != budget or budget < 0:
            raise ValueError(f"budget must be a non-negative integer, got {budget!r}")
        if entry_window_s is not None and not (
            math.isfinite(entry_window_s) and entry_window_s > 0
        ):
            raise ValueError(f"entry_window_s must be positive and finite, got {entry_window_s!r}")
        self.threshold = float(threshold)
        self.min_interval_s = float(min_interval_s)
        self.budget = int(budget)
        self.entry_window_s = entry_window_s
        self.schedule = None if schedule is None else tuple(sorted(float(t) for t in schedule))
        self._asked = 0
        self._last_ask_s: float | None = None
        self._lock = threading.Lock()

    @property
    def asked(self) -> int:
        """Questions recorded so far."""
        return self._asked

    @property
    def remaining(self) -> int:
        return self.budget - self._asked

    def restore(self, asked: int, last_ask_s: float | None) -> None:
        """Continue a session that already asked ``asked`` questions (after a restart)."""
        with self._lock:
            self._asked = int(asked)
            self._last_ask_s = last_ask_s

    def should_ask(
        self,
        uncertainty: ArrayLike,
        now_s: float,
        *,
        segment_start_s: float | None = None,
    ) -> bool:
        """True if any ``uncertainty (d,)`` entry is over the threshold and the interval,
        the budget and (with ``entry_window_s``) the segment entry allow; with a
        ``schedule``, True when a scheduled time has come that has no question yet.

        ``now_s`` and ``segment_start_s`` are times in seconds on the caller's clock.
        """
        v = np.asarray(uncertainty, dtype=np.float64)
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"uncertainty must be a non-empty 1-D array, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("uncertainty contains NaN or inf")
        if not math.isfinite(now_s):
            raise ValueError(f"now_s must be finite, got {now_s!r}")
        if self.schedule is not None:
            with self._lock:
                due = sum(1 for t in self.schedule if t <= now_s + 1e-9)
                return self._asked < min(due, self.budget)
        if (
            self.entry_window_s is not None
            and segment_start_s is not None
            and now_s - segment_start_s > self.entry_window_s
        ):
            return False
        with self._lock:
            if self._asked >= self.budget:
                return False
            if self._last_ask_s is not None and now_s - self._last_ask_s < self.min_interval_s:
                return False
        return bool(np.any(v > self.threshold))

    def record_ask(self, now_s: float) -> None:
        """Count a question raised at ``now_s`` seconds."""
        if not math.isfinite(now_s):
            raise ValueError(f"now_s must be finite, got {now_s!r}")
        with self._lock:
            self._asked += 1
            self._last_ask_s = float(now_s)


def calibrate_threshold(
    questions_at: Callable[[float], float],
    target: float,
    *,
    low: float = 0.05,
    high: float = MAX_UNCERTAINTY,
    iterations: int = 8,
) -> tuple[float, float]:
    """Bisect the threshold until ``questions_at(threshold)`` (the mean questions per
    session that simulated participants get; non-increasing in the threshold) is
    closest to ``target``.

    Returns:
        ``(threshold, questions)``: the best threshold tried and its question rate.
    """
    if not (math.isfinite(target) and target > 0):
        raise ValueError(f"target must be positive and finite, got {target!r}")
    if not (0.0 < low < high):
        raise ValueError(f"need 0 < low < high, got low={low!r}, high={high!r}")
    if iterations < 1:
        raise ValueError(f"iterations must be positive, got {iterations!r}")
    best: tuple[float, float] | None = None
    lo, hi = low, high
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        rate = float(questions_at(mid))
        if best is None or abs(rate - target) < abs(best[1] - target):
            best = (mid, rate)
        if rate > target:
            lo = mid  # too many questions: raise the threshold
        else:
            hi = mid
    assert best is not None
    return best
