"""The two small protocols through which the mission talks to the learner and to
people (docs/architecture.md §1), so that ``sim`` runs headless with no model, web server or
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
        uncertainty: ``(5,)`` epistemic spread of each behaviour in its own units over
            the spread of a preference uniform over its range (0 certain, 1 the prior,
            at most √3): the one scale on which every condition's query policy reads
            uncertainty.
    """

    mean: Behaviour
    var_f: NDArray[np.float64]
    uncertainty: NDArray[np.float64]

    @property
    def var_norm(self) -> NDArray[np.float64]:
        """``(5,)`` the squared :attr:`uncertainty` (a variance ratio)."""
        out: NDArray[np.float64] = self.uncertainty**2
        return out


@dataclass(frozen=True)
class GuidanceQuery:
    """A request for human guidance at one decision point.

    Attributes:
        decision_index: running number of the decision point in the mission.
        sim_time_s: simulated time of the decision, seconds.
        descriptors: ``(D,)`` standardised place descriptors x, the model's inputs
            (:data:`sim.descriptors.DESCRIPTOR_NAMES`).
        features: ``(F,)`` swarm-state features recorded for analysis
            (:data:`sim.features.FEATURE_NAMES`); never the model's inputs.
        scene: scene type under the swarm (e.g. ``"park"``).
        segment_index: running number of the scene segment (a stretch of flight over one
            scene type) the swarm is in.
        segment_start_s: simulated time the swarm entered that segment.
        current: the behaviour the swarm flies now.
        estimate: the learner's prediction here.
    """

    decision_index: int
    sim_time_s: float
    descriptors: NDArray[np.float64]
    features: NDArray[np.float64]
    scene: str
    segment_index: int
    segment_start_s: float
    current: Behaviour
    estimate: PreferenceEstimate


class PreferenceSource(Protocol):
    """The learner, seen from the mission."""

    def predict(self, descriptors: NDArray[np.float64], *, scene: str) -> PreferenceEstimate:
        """Predict H at place descriptors ``(D,)`` (standardised, site-wide statistics)
        in the scene segment of type ``scene``."""
        ...


class Guidance(Protocol):
    """People, seen from the mission."""

    def should_ask(self, query: GuidanceQuery) -> bool:
        """Whether to ask a person here (the query policy: threshold, interval, budget)."""
        ...

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        """Ask and wait; the preferred behaviour H', or ``None`` when the query expired.

        The mission calls this only after :meth:`should_ask` said yes; while it
        waits the swarm hovers. The answer is flown for the rest of the scene
        segment and at least ``MissionConfig.answer_hold_min_s``; ``None`` (expired)
        leaves the swarm on the prediction, what the model predicts this person
        prefers.
        """
        ...


class FixedPreference:
    """A :class:`PreferenceSource` that always predicts the same behaviour, certain."""

    def __init__(self, behaviour: Behaviour) -> None:
        self._estimate = PreferenceEstimate(
            mean=behaviour, var_f=np.zeros(5), uncertainty=np.zeros(5)
        )

    def predict(self, descriptors: NDArray[np.float64], *, scene: str) -> PreferenceEstimate:
        return self._estimate


class NoGuidance:
    """A :class:`Guidance` that never asks (headless runs and benchmarks)."""

    def should_ask(self, query: GuidanceQuery) -> bool:
        return False

    def ask(self, query: GuidanceQuery) -> Behaviour | None:
        return None
