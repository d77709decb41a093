"""Mission progress and task quality (docs/method.md §6): area seen and victims found.

Each drone's downward camera sees a disc of radius ``h tan(FOV/2)`` (capped);
progress is the share of coverage cells seen. A victim inside a footprint is
detected at a rate that falls with height, ``rate = r0 exp(−h / h_ref)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

HALF_FOV_RAD = math.radians(30.0)
MAX_FOOTPRINT_M = 40.0
DETECT_RATE_PER_S = 2.0
DETECT_HEIGHT_REF_M = 30.0


@dataclass(frozen=True, eq=False)
class CoverageState:
    """What :class:`CoverageTracker` has seen, for its ``export_state`` / ``restore_state``.

    Attributes:
        seen: ``(C, C)`` coverage cells seen.
        detected: ``(V,)`` victims detected.
        rng: the detection draws' generator state (``bit_generator.state``).
    """

    seen: NDArray[np.bool_]
    detected: NDArray[np.bool_]
    rng: dict[str, Any]


class CoverageTracker:
    """Coverage cells and victim detections over a square site."""

    def __init__(
        self, size_m: float, victims_m: NDArray[np.float64], *, seed: int, cell_m: float = 4.0
    ) -> None:
        self.cell_m = cell_m
        self.n_cells = math.ceil(size_m / cell_m)
        self.seen = np.zeros((self.n_cells, self.n_cells), dtype=bool)
        centers = (np.arange(self.n_cells) + 0.5) * cell_m
        self._cx = centers
        self.victims_m = np.asarray(victims_m, dtype=np.float64).reshape(-1, 3)
        self.detected = np.zeros(len(self.victims_m), dtype=bool)
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))

    @property
    def progress(self) -> float:
        return float(self.seen.mean())

    def update(self, positions_m: NDArray[np.float64], water_level_m: float, dt_s: float) -> None:
        """Mark what drones at ``positions_m`` ``(n, 3)`` see during ``dt_s`` seconds."""
        heights = np.maximum(positions_m[:, 2] - water_level_m, 0.0)
        radii = np.minimum(heights * math.tan(HALF_FOV_RAD), MAX_FOOTPRINT_M)
        for (x, y, _), r in zip(positions_m, radii, strict=True):
            if r <= 0.0:
                continue
            c0 = max(int((x - r) / self.cell_m), 0)
            c1 = min(int((x + r) / self.cell_m) + 1, self.n_cells)
            r0 = max(int((y - r) / self.cell_m), 0)
            r1 = min(int((y + r) / self.cell_m) + 1, self.n_cells)
            if c0 >= c1 or r0 >= r1:
                continue
            dx = self._cx[c0:c1][None, :] - x
            dy = self._cx[r0:r1][:, None] - y
            self.seen[r0:r1, c0:c1] |= dx * dx + dy * dy <= r * r
        if len(self.victims_m) == 0 or self.detected.all():
            return
        d_xy = np.linalg.norm(self.victims_m[None, :, :2] - positions_m[:, None, :2], axis=2)
        rate = DETECT_RATE_PER_S * np.exp(-heights / DETECT_HEIGHT_REF_M)
        p_miss = np.where(d_xy <= radii[:, None], np.exp(-rate[:, None] * dt_s), 1.0)
        p_detect = 1.0 - np.prod(p_miss, axis=0)
        hits = self._rng.random(len(self.victims_m)) < p_detect
        self.detected |= hits

    def export_state(self) -> CoverageState:
        return CoverageState(
            seen=self.seen.copy(),
            detected=self.detected.copy(),
            rng=dict(self._rng.bit_generator.state),
        )

    def restore_state(self, state: CoverageState) -> None:
        """Continue from an exported state.

        Raises:
            ValueError: the state is of another grid or number of victims.
        """
        if state.seen.shape != self.seen.shape or state.detected.shape != self.detected.shape:
            raise ValueError(
                f"coverage state of shapes {state.seen.shape}, {state.detected.shape}; "
                f"this site needs {self.seen.shape}, {self.detected.shape}"
            )
        self.seen = state.seen.astype(bool, copy=True)
        self.detected = state.detected.astype(bool, copy=True)
        self._rng.bit_generator.state = state.rng
