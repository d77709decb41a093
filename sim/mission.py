"""The PLBA mission loop (paper Algorithm 1, docs/method.md §5) against two protocols.

A :class:`Mission` owns a site, a pybullet :class:`~sim.world.World` and the
swarm. :meth:`Mission.step` advances one control period; when a decision is due
it runs Algorithm 1's body: place descriptors at the swarm's centroid →
``preference.predict`` → maybe ``guidance.ask`` (the call may block; simulated
time stands still meanwhile, so the swarm hovers) → free region → formation
adjustment → H''. An answer is held as the target for the rest of its scene
segment and for at least ``config.answer_hold_min_s``: a segment is the stretch of
flight over one scene type, which changes only once the swarm has really entered
another (:mod:`sim.segments`). No question is raised while a hold is in force, nor
within ``config.query_gap_after_answer_s`` of the last answer or expiry. A question
that expires leaves the swarm on the prediction (what the model predicts this
participant prefers), held for nothing. Snapshots and metrics may be read from
other threads.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from types import TracebackType

import numpy as np
from numpy.typing import NDArray

from sim.behaviour import DEFAULT, RANGE_HIGH, Behaviour
from sim.coverage import CoverageTracker
from sim.decision import (
    FORMATION_CODE_BAND,
    Adjustment,
    adjust,
    check_estimate,
    local_region,
    window_half_m,
    window_radius_m,
)
from sim.features import compute_features
from sim.flocking import FlockingParams, flocking_velocity, pairwise_dist, shill_range_m
from sim.formations import FormationAdjuster, assign_slots
from sim.mission_state import MissionState
from sim.navigator import TRAIL_STEP_M, Navigator
from sim.protocols import Guidance, GuidanceQuery, PreferenceSource
from sim.proximity import ProximityIndex
from sim.records import DecisionRecord, MissionConfig, MissionMetrics, SwarmSnapshot
from sim.regions import ConvexRegion
from sim.segments import SegmentState, next_segment
from sim.site import Site
from sim.site_cache import shared_site
from sim.swarm_state import SafetyMonitor, spawn_positions
from sim.world import DroneDynamics, World

log = logging.getLogger(__name__)

MAX_TURN_RATE_RAD_S = math.radians(40.0)
MAX_HEIGHT_M = 80.0
CARROT_FRACTION = 0.85
"""The formation centre travels at this share of the speed cap, so drones behind their
slots can catch up without exceeding the cap."""
CANDIDATE_STEPS = 10


class Mission:
    """One headless mission; see the module docstring."""

    def __init__(
        self,
        config: MissionConfig,
        preference: PreferenceSource,
        guidance: Guidance,
        *,
        on_decision: Callable[[DecisionRecord], None] | None = None,
        flocking: FlockingParams | None = None,
    ) -> None:
        self.config = config
        self._preference = preference
        self._guidance = guidance
        self._on_decision = on_decision
        self._params = flocking or FlockingParams()
        self._lock = threading.RLock()
        # the site and what is derived from it are shared, read-only, by every mission
        # of the same (seed, scene types, size); the pybullet world is this mission's own
        shared = shared_site(config.seed, scene_types=config.scene_types, size_m=config.size_m)
        self._site = shared.site
        self._obstacles = shared.obstacles
        self._places = shared.places
        n = config.num_drones
        start, positions = spawn_positions(self._site, self._obstacles, n, DEFAULT)
        self._world = World(self._site, positions, DroneDynamics(physics_hz=config.physics_hz))
        self._nav = Navigator(
            self._obstacles,
            self._site.bounds_m,
            lane_spacing_m=config.lane_spacing_m,
            water_level_m=self._site.water_level_m,
            start_m=start,
        )
        self._coverage = CoverageTracker(config.size_m, self._site.victims_m, seed=config.seed)
        self._monitor = SafetyMonitor(n, dynamics=self._world.dynamics)
        self._adjuster = FormationAdjuster(n)
        self._behaviour = DEFAULT
        self._adjustment: Adjustment | None = None
        self._region: ConvexRegion | None = None
        self._perm = np.arange(n)
        self._heading = math.atan2(*self._nav.tangent()[::-1])
        # the obstacle window and the obstacle candidates, with what they were made from
        self._window: tuple[NDArray[np.float64], float] = (start.copy(), 200.0)
        self._local = self._obstacles.local(*self._window)
        self._prox = ProximityIndex(self._obstacles)
        self._candidates_at: tuple[NDArray[np.float64], float] = (positions.copy(), 0.0)
        self._candidates = self._prox.candidates(*self._candidates_at)
        self._contacts: set[tuple[int, int]] = set()
        self._time_s = 0.0
        self._steps = 0
        self._next_decision_s = 0.0
        self._decisions = 0
        self._decision_ms: list[float] = []
        self._last_change_s = 0.0
        self._segment = SegmentState()
        self._held: Behaviour | None = None
        self._held_since_s: float | None = None
        self._held_segment = -1
        self._last_answer_s: float | None = None
        self._finished = False
        self._positions, self._velocities = self._world.state()
        self._slots = self._positions.copy()
        self._trajectory: list[tuple[float, NDArray[np.float64]]] = []

    # -- public state ------------------------------------------------------------------------

    @property
    def site(self) -> Site:
        return self._site

    @property
    def sim_time_s(self) -> float:
        return self._time_s

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def progress(self) -> float:
        return self._coverage.progress

    @property
    def behaviour(self) -> Behaviour:
        """H'' flown now."""
        return self._behaviour

    def snapshot(self) -> SwarmSnapshot:
        with self._lock:
            z = self._site.water_level_m + self._behaviour.height_m
            ahead = self._nav.path_ahead()
            path = np.column_stack([ahead, np.full(len(ahead), z)])
            region = self._region.vertices() if self._region is not None else np.zeros((0, 2))
            return SwarmSnapshot(
                positions_m=self._positions.copy(),
                velocities_mps=self._velocities.copy(),
                path_m=path,
                region_xy_m=region,
                slots_m=self._slots.copy(),
                scene=self._segment.scene or self._site.scene_at(self._positions.mean(axis=0)[:2]),
                formation=self._adjustment.formation if self._adjustment else "column",
                sim_time_s=self._time_s,
            )

    def metrics(self) -> MissionMetrics:
        """Objective measures so far (coverage, victims, safety); see :class:`MissionMetrics`."""
        with self._lock:
            return self._monitor.metrics(self._coverage, self._time_s, self._decisions)

    def trajectory(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Trajectory log at 1 Hz: times ``(T,)`` and positions ``(T, N, 3)``."""
        with self._lock:
            if not self._trajectory:
                return np.zeros(0), np.zeros((0, self.config.num_drones, 3))
            return (
                np.array([t for t, _ in self._trajectory]),
                np.stack([p for _, p in self._trajectory]),
            )

    @property
    def decisions(self) -> int:
        """Decision points run so far (also those before a :meth:`restore`)."""
        return self._decisions

    # -- state -------------------------------------------------------------------------------

    def export_state(self) -> MissionState:
        """Everything needed to continue this mission elsewhere (:mod:`sim.mission_state`).

        Meant to be called right after a decision (from ``on_decision``); a mission
        restored from it continues with the control steps that follow that decision.
        """
        n = self.config.num_drones
        # a fallback column trails the route at up to the widest spacing
        trail_points = int(n * RANGE_HIGH[0] / TRAIL_STEP_M) + 3
        with self._lock:
            return MissionState(
                config=self.config,
                time_s=self._time_s,
                steps=self._steps,
                next_decision_s=self._next_decision_s,
                decisions=self._decisions,
                last_change_s=self._last_change_s,
                segment=self._segment,
                held=self._held,
                held_since_s=self._held_since_s,
                held_segment=self._held_segment,
                last_answer_s=self._last_answer_s,
                behaviour=self._behaviour,
                adjustment=self._adjustment,
                region=self._region,
                perm=np.asarray(self._perm, dtype=np.int64).copy(),
                heading_rad=float(self._heading),
                window_center_m=self._window[0].copy(),
                window_radius_m=float(self._window[1]),
                candidates_at_m=self._candidates_at[0].copy(),
                candidates_radius_m=float(self._candidates_at[1]),
                contacts=tuple(sorted(self._contacts)),
                slots_m=self._slots.copy(),
                finished=self._finished,
                world=self._world.export_state(),
                navigator=self._nav.export_state(trail_points=trail_points),
                coverage=self._coverage.export_state(),
                monitor=self._monitor.export_state(),
            )

    def restore(self, state: MissionState) -> None:
        """Continue from ``state`` (exported by a mission of the same configuration):
        simulated time, drones, route, behaviour, held answer and segment, coverage and
        safety counters. The in-memory :meth:`trajectory` starts at the restore.

        Raises:
            ValueError: ``state`` comes from another configuration (nothing is changed)
                or is malformed (the mission may be half restored: build a new one).
        """
        if state.config != self.config:
            raise ValueError(
                f"the mission state is of configuration {state.config}, not {self.config}"
            )
        n = self.config.num_drones
        for name, shape in (("perm", (n,)), ("slots_m", (n, 3)), ("candidates_at_m", (n, 3))):
            if np.shape(getattr(state, name)) != shape:
                raise ValueError(f"mission state {name} must have shape {shape}")
        with self._lock:
            self._world.restore_state(state.world)
            self._nav.restore_state(state.navigator)
            self._coverage.restore_state(state.coverage)
            self._monitor.restore_state(state.monitor)
            self._time_s = state.time_s
            self._steps = state.steps
            self._next_decision_s = state.next_decision_s
            self._decisions = state.decisions
            self._last_change_s = state.last_change_s
            self._segment = state.segment
            self._held = state.held
            self._held_since_s = state.held_since_s
            self._held_segment = state.held_segment
            self._last_answer_s = state.last_answer_s
            self._behaviour = state.behaviour
            self._adjustment = state.adjustment
            self._region = state.region
            self._perm = state.perm.copy()
            self._heading = state.heading_rad
            self._window = (state.window_center_m.copy(), state.window_radius_m)
            self._local = self._obstacles.local(*self._window)
            self._candidates_at = (state.candidates_at_m.copy(), state.candidates_radius_m)
            self._candidates = self._prox.candidates(*self._candidates_at)
            self._contacts = {(int(a), int(b)) for a, b in state.contacts}
            self._slots = state.slots_m.copy()
            self._finished = state.finished
            self._positions, self._velocities = self._world.state()
            self._trajectory = []

    # -- loop --------------------------------------------------------------------------------

    def step(self) -> None:
        """Advance one control period (``1 / control_hz`` s), deciding first when due."""
        if self._finished:
            return
        if self._time_s + 1e-9 >= self._next_decision_s:
            self._decide()
        with self._lock:
            self._control()

    def run(self, duration_s: float | None = None) -> MissionMetrics:
        """Step until finished (or for ``duration_s`` of simulated time)."""
        end = math.inf if duration_s is None else self._time_s + duration_s
        while not self._finished and self._time_s < end - 1e-9:
            self.step()
        return self.metrics()

    @property
    def decision_wall_ms(self) -> list[float]:
        """Wall time of each decision point's own work (features, prediction, IRIS,
        adjustment; not the wait for a person), milliseconds."""
        return list(self._decision_ms)

    def _decide(self) -> None:
        started = time.perf_counter()
        with self._lock:
            pos, vel = self._positions, self._velocities
            centroid = pos.mean(axis=0)[:2]
            segment = next_segment(self._segment, self._site, centroid, self._time_s)
            self._segment = segment
            self._release_hold()
            scene = str(segment.scene)
            descriptors = self._places.at(centroid, scene=scene)
            area = self._region.area_m2() if self._region is not None else 0.0
            x = compute_features(
                self._world,
                pos,
                vel,
                formation_code=self._behaviour.formation,
                progress=self._coverage.progress,
                obstacles=self._local,
                region_area_m2=area,
            )
            estimate = self._preference.predict(descriptors, scene=scene)
            check_estimate(estimate)
            query = GuidanceQuery(
                decision_index=self._decisions,
                sim_time_s=self._time_s,
                descriptors=descriptors,
                features=x,
                scene=scene,
                segment_index=segment.index,
                segment_start_s=segment.start_s,
                current=self._behaviour,
                estimate=estimate,
            )
            held = self._held
            gap = self.config.query_gap_after_answer_s
            quiet = (
                self._last_answer_s is not None and self._time_s - self._last_answer_s < gap - 1e-6
            )
        asked = held is None and not quiet and bool(self._guidance.should_ask(query))
        preferred: Behaviour | None = None
        expired = False
        prediction = estimate.mean.clipped()
        target = held if held is not None else prediction
        if asked:
            waited = time.perf_counter()
            preferred = self._guidance.ask(query)  # may block; no lock held
            started += time.perf_counter() - waited
            if preferred is None:
                # expired: the participant's own predicted behaviour, held for nothing
                expired, target = True, prediction
            else:
                target = held = preferred.clipped()
        with self._lock:
            if asked:
                self._last_answer_s = self._time_s
            if asked and not expired:
                self._held, self._held_since_s = held, self._time_s
                self._held_segment = segment.index
            record = self._apply(
                target, query, asked=asked, preferred=preferred, expired=expired, held=held
            )
        self._decision_ms.append(1e3 * (time.perf_counter() - started))
        if self._on_decision is not None:
            self._on_decision(record)

    def _release_hold(self) -> None:
        """Let go of the held answer once its segment has ended and it has been flown for
        ``answer_hold_min_s`` (an answer given near a segment's end is carried into the
        next segment until then)."""
        if self._held is None or self._held_since_s is None:
            return
        minimum_over = self._time_s - self._held_since_s >= self.config.answer_hold_min_s - 1e-6
        if minimum_over and self._segment.index != self._held_segment:
            self._held, self._held_since_s = None, None

    def _apply(
        self,
        target: Behaviour,
        query: GuidanceQuery,
        *,
        asked: bool,
        preferred: Behaviour | None,
        expired: bool,
        held: Behaviour | None,
    ) -> DecisionRecord:
        n = self.config.num_drones
        water = self._site.water_level_m
        wanted = target
        target = self._ensure_path(target)
        z = water + target.height_m
        carrot = self._nav.carrot_m
        half = window_half_m(n, target)
        self._window = (np.array(carrot, dtype=np.float64), window_radius_m(target, half_m=half))
        self._local = self._obstacles.local(*self._window)
        region = local_region(
            self._local,
            carrot,
            band_m=(
                min(float(self._positions[:, 2].min()), z) - target.safety_m,
                max(float(self._positions[:, 2].max()), z) + target.safety_m,
            ),
            half_m=half,
            site_bounds_m=self._site.bounds_m,
        )
        adjustment = adjust(
            self._adjuster,
            region,
            target,
            path_point_m=carrot,
            heading_rad=self._heading,
            current=self._adjustment.formation if self._adjustment else None,
            code_band=0.0 if held is not None else FORMATION_CODE_BAND,
        )
        if (
            self._adjustment is None
            or adjustment.behaviour != self._behaviour
            or adjustment.formation != self._adjustment.formation
        ):
            self._last_change_s = self._time_s
        self._adjustment, self._region = adjustment, region
        self._behaviour = adjustment.behaviour
        self._update_slots(reassign=True)
        record = DecisionRecord(
            index=self._decisions,
            sim_time_s=self._time_s,
            descriptors=query.descriptors,
            features=query.features,
            scene=query.scene,
            segment_index=query.segment_index,
            estimate=query.estimate,
            asked=asked,
            preferred=preferred,
            expired=expired,
            target=wanted,
            held=held is not None,
            adjusted=adjustment.behaviour,
            formation=adjustment.formation,
            loss=adjustment.loss,
            region_area_m2=region.area_m2() if region else 0.0,
            wanted_formation=adjustment.wanted,
            override=_overrides(wanted, target, adjustment),
            held_since_s=self._held_since_s if held is not None else None,
        )
        self._decisions += 1
        self._next_decision_s = self._time_s + self.config.decision_period_s
        return record

    def _ensure_path(self, target: Behaviour) -> Behaviour:
        """Replan the leg at the target height, climbing while it is blocked (the swarm
        changes height before it travels, see :meth:`_control`)."""
        height = self._nav.ensure_leg(target.height_m, target.safety_m, max_height_m=MAX_HEIGHT_M)
        if height == target.height_m:
            return target
        log.debug("no path at %.0f m; climbing to %.0f m", target.height_m, height)
        return Behaviour(
            target.inner_m, height, target.speed_mps, target.safety_m, target.formation
        )

    def _update_slots(self, *, reassign: bool) -> None:
        adj = self._adjustment
        if adj is None:
            return
        slots_xy = adj.slots_xy(self._nav.carrot_m, self._heading, self._nav.trail)
        if reassign:
            self._perm = assign_slots(self._positions, slots_xy)
        slots = np.empty((len(slots_xy), 3))
        slots[:, :2] = slots_xy[self._perm]
        slots[:, 2] = self._site.water_level_m + self._behaviour.height_m
        self._slots = slots

    def _control(self) -> None:
        cfg = self.config
        dt = 1.0 / cfg.control_hz
        pos, vel = self._positions, self._velocities
        b = self._behaviour
        # carrot: advance along the path unless the swarm lags behind its slots
        behind = self._slots[:, :2] - pos[:, :2]
        lag = math.sqrt(float(np.einsum("ij,ij->i", behind, behind).max()))
        # change height on the spot before travelling: the leg is planned at the target
        # height only, and the slots come from a region free over the whole transition
        z_target = self._site.water_level_m + b.height_m
        level = float(np.abs(pos[:, 2] - z_target).max()) < max(2.0, 0.5 * b.safety_m)
        moving = lag < b.inner_m + b.safety_m and level
        if moving:
            self._nav.advance(CARROT_FRACTION * b.speed_mps * dt)
        tangent = self._nav.tangent()
        want = math.atan2(tangent[1], tangent[0])
        diff = (want - self._heading + math.pi) % (2.0 * math.pi) - math.pi
        turn = MAX_TURN_RATE_RAD_S * dt
        self._heading += min(max(diff, -turn), turn)
        self._update_slots(reassign=self._steps % 10 == 0)
        direction = (
            CARROT_FRACTION * np.array([tangent[0], tangent[1], 0.0])
            if moving and not self._nav.done
            else np.zeros(3)
        )
        # obstacles within shill range: candidates refreshed every CANDIDATE_STEPS steps
        # with a margin for the flight in between, exact closest points every step
        radius = b.safety_m + shill_range_m(self._params, b.speed_mps) + 1.0
        if self._steps % CANDIDATE_STEPS == 0:
            margin = b.speed_mps * CANDIDATE_STEPS * dt + 2.0
            self._candidates_at = (pos.copy(), radius + margin)
            self._candidates = self._prox.candidates(*self._candidates_at)
        dist, close = self._prox.closest_points(pos, radius, self._candidates)
        # the state read at the end of the previous step is accounted here, once
        clearance = dist.min(axis=1) if dist.shape[1] else np.full(len(pos), np.inf)
        # settled: the behaviour has held for settle_s and every drone is near its slot
        settled = self._time_s - self._last_change_s >= cfg.settle_s
        if settled:
            off = self._slots[:, :2] - pos[:, :2]
            settled = math.sqrt(float(np.einsum("ij,ij->i", off, off).max())) <= (
                0.1 * b.inner_m + 0.5
            )
        pair = pairwise_dist(pos)
        self._monitor.update(
            pos, vel, clearance, b, self._contacts, dt=dt, settled=settled, pair_dist_m=pair
        )
        v_cmd = flocking_velocity(
            pos,
            vel,
            slots_m=self._slots,
            direction=direction,
            behaviour=b,
            obstacle_dist_m=dist,
            obstacle_point_m=close,
            params=self._params,
            ground_z_m=self._site.water_level_m,
            pair_dist_m=pair,
        )
        self._world.step(v_cmd, dt)
        self._time_s += dt
        self._steps += 1
        self._positions, self._velocities = self._world.state()
        self._contacts = self._world.contacts()
        if self._steps % 5 == 0:
            self._coverage.update(self._positions, self._site.water_level_m, 5 * dt)
        if self._steps % max(1, round(cfg.control_hz)) == 0:
            self._trajectory.append((self._time_s, self._positions.copy()))
        if self._nav.done or self._time_s >= cfg.max_duration_s - 1e-9:
            self._finished = True

    # -- lifetime ----------------------------------------------------------------------------

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        with self._lock:
            self._finished = True
            self._world.close()

    def __enter__(self) -> Mission:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _overrides(wanted: Behaviour, target: Behaviour, adjustment: Adjustment) -> str | None:
    """Why what is flown differs from ``wanted`` (the prediction or the held answer):
    a climb because no route was found at the wanted height (``target`` is the wanted
    behaviour at the height that has one), the adjuster's formation override."""
    reasons = []
    if target.height_m != wanted.height_m:
        reasons.append(
            f"no route at {wanted.height_m:.0f} m up here, so the swarm flies at "
            f"{target.height_m:.0f} m"
        )
    if adjustment.override is not None:
        reasons.append(adjustment.override)
    return "; ".join(reasons) or None
