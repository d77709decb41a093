"""The two small protocols through which the mission talks to the learner and to
people (DESIGN §1), so that ``sim`` runs headless with no model, web server or
database present.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from sim.behaviour import Behaviour


@dataclass(frozen=True)
class PreferenceEstimate:
    """What the learner predicts at one decision point.

    Attributes:
        mean: predicted behaviour H.
        var_f: ``(5,)`` epistemic variance of each behaviour, in its unit squared.
        var_norm: ``(5,)`` epistemic variance over the prior variance (0 … ~1).
    """

    mean: Behaviour
    var_f: NDArray[np.float64]
    var_norm: NDArray[np.float64]


@dataclass(frozen=True)
class GuidanceQuery:
    """A request for human guidance at one decision point.

    Attributes:
        decision_index: running number of the decision point in the mission.
        sim_time_s: simulated time of the decision, seconds.
        features: ``(D,)`` raw environment features x.
        scene: scene type under the swarm (e.g. ``"park"``).
        current: the behaviour the swarm flies now.
        estimate: the learner's prediction here.
    """

    decision_index: int
    sim_time_s: float
    features: NDArray[np.float64]
    scene: str
    current: Behaviour
    estimate: PreferenceEstimate


class PreferenceSource(Protocol):
    """The learner, seen from the mission."""

    def predict(self, features: NDArray[np.float64]) -> PreferenceEstimate:
        """Predict H at ``features`` ``(D,)``."""
        ...


class Guidance(Protocol):
    """People, seen from the mission."""

    def should_ask(self, query: GuidanceQuery) -> bool:
        """Whether to ask a person here (the query policy: threshold, interval, budget)."""
        ...

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        """Ask and wait; the preferred behaviour H', or ``None`` when the query expired.

        The mission calls this only after :meth:`should_ask` said yes; while it
        waits the swarm hovers. ``None`` makes the mission fall back to
        :data:`sim.behaviour.CONSERVATIVE`.
        """
        ...


class FixedPreference:
    """A :class:`PreferenceSource` that always predicts the same behaviour, certain."""

    def __init__(self, behaviour: Behaviour) -> None:
        self._estimate = PreferenceEstimate(mean=behaviour, var_f=np.zeros(5), var_norm=np.zeros(5))

    def predict(self, features: NDArray[np.float64]) -> PreferenceEstimate:
        return self._estimate


class NoGuidance:
    """A :class:`Guidance` that never asks (headless runs and benchmarks)."""

    def should_ask(self, query: GuidanceQuery) -> bool:
        return False

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        return None
