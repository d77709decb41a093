"""Active query policy (paper Algorithm 1, DESIGN §2.4).

Ask a person for guidance when the normalised epistemic variance
``var f_p(x) / prior var_p`` of any output exceeds a threshold, no sooner
than ``min_interval_s`` after the last question and at most ``budget`` times
per session. Aleatoric noise (``var_y − var_f``) never raises a query.
"""

from __future__ import annotations

import math
import threading

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._checks import as_matrix
from models.base import PreferenceModel


class QueryPolicy:
    """When to ask for guidance, per session.

    Args:
        threshold: normalised epistemic variance (dimensionless, ~0 … 1) above
            which an output counts as uncertain.
        min_interval_s: fewest seconds between two questions.
        budget: most questions per session.
    """

    def __init__(self, *, threshold: float, min_interval_s: float, budget: int) -> None:
        if not math.isfinite(threshold) or threshold <= 0:
            raise ValueError(f"threshold must be finite and positive, got {threshold!r}")
        if not math.isfinite(min_interval_s) or min_interval_s < 0:
            raise ValueError(f"min_interval_s must be finite and >= 0, got {min_interval_s!r}")
        if int(budget) != budget or budget < 0:
            raise ValueError(f"budget must be a non-negative integer, got {budget!r}")
        self.threshold = float(threshold)
        self.min_interval_s = float(min_interval_s)
        self.budget = int(budget)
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

    @property
    def last_ask_s(self) -> float | None:
        return self._last_ask_s

    @staticmethod
    def calibrate(model: PreferenceModel, X: ArrayLike, quantile: float = 0.95) -> float:
        """See :func:`calibrate`."""
        return calibrate(model, X, quantile)

    def should_ask(self, var_norm: ArrayLike, now_s: float) -> bool:
        """True if any ``var_norm (d,)`` entry is over the threshold and interval and budget allow.

        ``now_s`` is the (simulated or wall) time in seconds on the caller's clock.
        """
        v = np.asarray(var_norm, dtype=np.float64)
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"var_norm must be a non-empty 1-D array, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("var_norm contains NaN or inf")
        if not math.isfinite(now_s):
            raise ValueError(f"now_s must be finite, got {now_s!r}")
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


def normalised_variance(model: PreferenceModel, X: ArrayLike) -> NDArray[np.float64]:
    """``(n, d)`` epistemic variance over prior variance at raw features ``X (n, D)``."""
    pred = model.predict(as_matrix(X, "X"))
    out: NDArray[np.float64] = pred.var_f / model.prior_var
    return out


def calibrate(model: PreferenceModel, X: ArrayLike, quantile: float = 0.95) -> float:
    """A threshold: the ``quantile`` of in-distribution normalised variance.

    ``X (n, D)`` are features the model is considered to know (e.g. its
    training inputs); per row the largest output's normalised variance is used,
    so about ``1 - quantile`` of such inputs would raise a query.
    """
    if not 0.0 < quantile < 1.0:
        raise ValueError(f"quantile must be in (0, 1), got {quantile!r}")
    worst = normalised_variance(model, X).max(axis=1)
    threshold = float(np.quantile(worst, quantile))
    return max(threshold, 1e-9)
