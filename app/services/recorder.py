"""What a session's mission writes (:class:`SessionRecorder`), through its
:class:`~app.services.sink.SessionSink`.

Each decision point is stored in one transaction with the trajectory flown up to it,
the session's simulated time and the whole mission state (:mod:`db.mission_state`),
so the saved state and the stored rows always agree: a mission continued from the
state neither loses a stretch of trajectory nor stores one twice.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from app.services.sink import SavedProgress, SessionSink
from sim.mission_state import MissionState
from sim.records import DecisionRecord, MissionMetrics, SwarmSnapshot


class SessionRecorder:
    """Buffers a session's trajectory samples and writes them with each decision.

    Args:
        sink: where the mission's rows go.
    """

    def __init__(self, sink: SessionSink) -> None:
        self._sink = sink
        self._trajectory: list[dict[str, Any]] = []

    @property
    def unsaved_samples(self) -> int:
        """Trajectory samples (one per drone and time) not written yet."""
        return len(self._trajectory)

    def sample(self, snapshot: SwarmSnapshot) -> None:
        """Buffer the drones' states at ``snapshot`` (written with the next decision)."""
        t = float(snapshot.sim_time_s)
        for i, (p, v) in enumerate(zip(snapshot.positions_m, snapshot.velocities_mps, strict=True)):
            self._trajectory.append(
                {
                    "sim_time_s": t,
                    "drone": i,
                    "x_m": float(p[0]),
                    "y_m": float(p[1]),
                    "z_m": float(p[2]),
                    "vx_mps": float(v[0]),
                    "vy_mps": float(v[1]),
                    "vz_mps": float(v[2]),
                }
            )

    def decision(
        self, record: DecisionRecord, *, idx: int, state: MissionState | None, progress: float
    ) -> None:
        """Store decision ``idx`` with the buffered trajectory, the simulated time and the
        mission's ``state`` after it, in one transaction; on an error nothing is written
        and the samples stay buffered."""
        samples, self._trajectory = self._trajectory, []
        saved = None
        if state is not None:
            saved = SavedProgress(state.decisions, state.time_s, progress, state.to_bytes())
        try:
            self._sink.decision(self._decision_row(record, idx), samples, saved)
        except BaseException:
            self._trajectory = samples + self._trajectory
            raise

    def flush(self, sim_time_s: float) -> None:
        """The last write: buffered samples and how far the mission has come."""
        samples, self._trajectory = self._trajectory, []
        try:
            self._sink.flush(samples, sim_time_s)
        except BaseException:
            self._trajectory = samples + self._trajectory
            raise

    def metrics(self, metrics: MissionMetrics) -> None:
        """The mission's objective measures, as an event (None where nothing was observed)."""
        payload = {
            name: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for name, v in asdict(metrics).items()
        }
        self._sink.event("mission_metrics", payload)

    @staticmethod
    def _decision_row(record: DecisionRecord, idx: int) -> dict[str, Any]:
        estimate = record.estimate
        return {
            "idx": idx,
            "sim_time_s": record.sim_time_s,
            "scene": record.scene,
            "descriptors": record.descriptors.tolist(),
            "features": record.features.tolist(),
            "held": record.held,
            "segment_idx": record.segment_index,
            "pred": estimate.mean.as_tuple(),
            "var": estimate.var_f.tolist(),
            "var_norm_max": float(np.max(estimate.var_norm)),
            "asked": record.asked,
            "adj": record.adjusted.as_tuple(),
            "formation": record.formation,
            "formation_wanted": record.wanted_formation,
            "override": record.override,
            "loss": record.loss,
            "region_area_m2": record.region_area_m2,
        }
