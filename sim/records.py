"""Value types of a mission: its configuration, decision records, snapshots and metrics."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.behaviour import Behaviour
from sim.protocols import PreferenceEstimate
from sim.site import SCENE_TYPES


@dataclass(frozen=True, slots=True)
class MissionConfig:
    """How a mission runs.

    Attributes:
        seed: site and mission seed; the same seed gives the same mission.
        num_drones: drones in the swarm.
        scene_types: scene types laid out on the site (``None``: all eight).
        decision_period_s: simulated time between decision points.
        control_hz: flocking control rate.
        physics_hz: pybullet rate (at least 60).
        max_duration_s: the mission ends after this much simulated time.
        size_m: side of the site.
        lane_spacing_m: distance between the lanes of the coverage route.
        settle_s: time after a behaviour change before the formation can count as settled
            (it also needs every drone within ``0.1 inner + 0.5 m`` of its slot).
        answer_hold_min_s: an answer is flown for at least this long, and for the rest
            of its scene segment (whichever ends later), simulated seconds.
        query_gap_after_answer_s: no question is raised within this long of the last
            answer (or of the last question that expired), simulated seconds.
    """

    seed: int = 0
    num_drones: int = 5
    scene_types: tuple[str, ...] | None = None
    decision_period_s: float = 1.0
    control_hz: float = 20.0
    physics_hz: float = 60.0
    max_duration_s: float = 600.0
    size_m: float = 400.0
    lane_spacing_m: float = 40.0
    settle_s: float = 3.0
    answer_hold_min_s: float = 20.0
    query_gap_after_answer_s: float = 30.0

    def __post_init__(self) -> None:
        if self.num_drones < 1:
            raise ValueError(f"num_drones must be at least 1, got {self.num_drones}")
        for name in (
            "decision_period_s",
            "control_hz",
            "physics_hz",
            "max_duration_s",
            "lane_spacing_m",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        for name in ("answer_hold_min_s", "query_gap_after_answer_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and at least 0, got {value!r}")
        if self.physics_hz < 60.0 or self.physics_hz < self.control_hz:
            raise ValueError("physics_hz must be at least 60 and at least control_hz")
        if self.scene_types is not None:
            unknown = [s for s in self.scene_types if s not in SCENE_TYPES]
            if unknown or not self.scene_types:
                raise ValueError(f"bad scene_types {self.scene_types!r}; known: {SCENE_TYPES}")


@dataclass(frozen=True, eq=False)
class DecisionRecord:
    """One decision point of Algorithm 1.

    Attributes:
        index: running number in the mission.
        sim_time_s: simulated time of the decision.
        descriptors: ``(D,)`` standardised place descriptors x, the model's inputs
            (:data:`sim.descriptors.DESCRIPTOR_NAMES`).
        features: ``(F,)`` swarm-state features (:data:`sim.features.FEATURE_NAMES`),
            recorded for analysis only.
        scene: scene type of the scene segment the decision is in.
        segment_index: running number of the scene segment.
        estimate: the learner's prediction H with variances.
        asked: whether a person was asked.
        preferred: H' from the person, ``None`` if not asked or expired.
        expired: asked but not answered in time (then the target is the prediction).
        target: the behaviour handed to the adjuster: the prediction, or the answer held
            for the rest of its segment (and at least ``answer_hold_min_s``).
        held: whether ``target`` is a held answer rather than the prediction.
        adjusted: H'' flown after the behaviour adjustment.
        formation: prototype flown.
        loss: adjustment loss, ``None`` when no prototype fitted the region.
        region_area_m2: area of the free convex region.
        wanted_formation: the prototype the target asked for.
        override: why what is flown differs from the target (the formation did not fit
            the free space, no route at the target height), ``None`` when it does not;
            one sentence, or several joined by "; ".
        held_since_s: when the held answer was given (``None`` when nothing is held).
    """

    index: int
    sim_time_s: float
    descriptors: NDArray[np.float64]
    features: NDArray[np.float64]
    scene: str
    segment_index: int
    estimate: PreferenceEstimate
    asked: bool
    preferred: Behaviour | None
    expired: bool
    target: Behaviour
    held: bool
    adjusted: Behaviour
    formation: str
    loss: float | None
    region_area_m2: float
    wanted_formation: str = "column"
    override: str | None = None
    held_since_s: float | None = None


@dataclass(frozen=True, eq=False)
class SwarmSnapshot:
    """What a viewer draws at one instant (world frame, metres).

    Attributes:
        positions_m: ``(N, 3)`` drone positions.
        velocities_mps: ``(N, 3)`` drone velocities.
        path_m: ``(P, 3)`` planned path ahead of the formation at the flying height.
        region_xy_m: ``(k, 2)`` polygon of the current free convex region (may be empty).
        slots_m: ``(N, 3)`` formation slot of each drone.
        scene: scene type of the swarm's scene segment (what every page names).
        formation: prototype flown.
        sim_time_s: simulated time.
    """

    positions_m: NDArray[np.float64]
    velocities_mps: NDArray[np.float64]
    path_m: NDArray[np.float64]
    region_xy_m: NDArray[np.float64]
    slots_m: NDArray[np.float64]
    scene: str
    formation: str
    sim_time_s: float


@dataclass(frozen=True, slots=True)
class MissionMetrics:
    """Objective measures of a mission so far.

    Attributes:
        coverage_pct: share of the site seen by a drone's camera footprint, percent.
        victims_detected: victims found; ``victims_total`` on the site.
        min_inter_drone_m: smallest distance between two drones seen.
        min_clearance_m: smallest drone–obstacle distance seen; obstacles are only
            looked for within ``safety`` plus the shill range, so ``inf`` means none
            came that close (the minima and ratios are ``inf`` until observed).
        collisions: contact onsets between a drone and anything.
        speed_violations: control steps where a drone exceeded the speed cap
            (after the cap drops, against the braking envelope of
            :meth:`sim.world.DroneDynamics.braking_envelope`, plus 0.05 m/s).
        min_inner_ratio: smallest inter-drone distance over ``inner`` while settled.
        min_clearance_ratio: smallest clearance over ``safety`` while settled.
        sim_time_s: simulated time so far; ``decisions``: decision points run.
    """

    coverage_pct: float
    victims_detected: int
    victims_total: int
    min_inter_drone_m: float
    min_clearance_m: float
    collisions: int
    speed_violations: int
    min_inner_ratio: float
    min_clearance_ratio: float
    sim_time_s: float
    decisions: int
