"""What a session's mission writes to the database (:class:`SessionRecorder`).

Each decision point is stored in one transaction with the trajectory flown up to it,
the session's simulated time and the whole mission state (:mod:`db.mission_state`),
so the saved state and the stored rows always agree: a mission continued from the
state neither loses a stretch of trajectory nor stores one twice.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np

from db import Database, records
from db import live_loop as store
from db import mission_state as saved_missions
from sim.mission_state import MissionState
from sim.records import DecisionRecord, MissionMetrics, SwarmSnapshot


class SessionRecorder:
    """Buffers a session's trajectory samples and writes them with each decision.

    Args:
        database: where the mission's rows go.
        session_id: the session.
        model_version: the ``model_versions.id`` serving the session's predictions now
            (``None``: the prior, or a condition with no learned model), stored with
            each decision.
    """

    def __init__(
        self,
        database: Database,
        session_id: str,
        model_version: Callable[[], int | None] = lambda: None,
    ) -> None:
        self._database = database
        self.session_id = session_id
        self._model_version = model_version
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
        try:
            with self._database.transaction():
                self._add_decision(record, idx)
                store.add_trajectory(self._database, self.session_id, samples)
                records.update_sim_time(self._database, self.session_id, record.sim_time_s)
                if state is not None:
                    saved_missions.save(
                        self._database,
                        self.session_id,
                        decisions=state.decisions,
                        sim_time_s=state.time_s,
                        progress=progress,
                        state=state.to_bytes(),
                    )
        except BaseException:
            self._trajectory = samples + self._trajectory
            raise

    def flush(self, sim_time_s: float) -> None:
        """The last write: buffered samples and how far the mission has come."""
        samples, self._trajectory = self._trajectory, []
        try:
            store.add_trajectory(self._database, self.session_id, samples)
            records.update_sim_time(self._database, self.session_id, sim_time_s)
        except BaseException:
            self._trajectory = samples + self._trajectory
            raise

    def metrics(self, metrics: MissionMetrics) -> None:
        """The mission's objective measures, as an event (None where nothing was observed)."""
        payload = {
            name: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for name, v in asdict(metrics).items()
        }
        records.add_session_event(self._database, self.session_id, "mission_metrics", payload)

    def _add_decision(self, record: DecisionRecord, idx: int) -> None:
        estimate = record.estimate
        store.add_decision(
            self._database,
            self.session_id,
            {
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
                "loss": record.loss,
                "region_area_m2": record.region_area_m2,
            },
            model_version=self._model_version(),
        )
