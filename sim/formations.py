"""Formation prototypes and the behaviour adjustment (DESIGN §2.1, §2.5 step 3).

A prototype is a set of unit-spaced slot offsets in the formation frame (x along
the direction of travel, y to the left); scaled by ``s`` its nearest slots are
``s`` metres apart. For each prototype a small convex program places the
formation inside the free region shrunk by ``safety``::

    min_{c, s}  ‖c − p‖² + w_s (s − inner)²
    s.t.        a_iᵀ (c + s R o_j) ≤ b_i − safety   for every plane i and slot j
                s ≥ inner

with ``p`` the path point and ``R`` the heading rotation. Each program is built
once with cvxpy parameters (DPP), so a solve reuses its compiled form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import cvxpy as _cvxpy
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from sim.regions import ConvexRegion

cp: Any = _cvxpy  # cvxpy's own annotations are partial

PROTOTYPE_CODES: Final[dict[str, float]] = {
    "column": 0.0,
    "diamond": 0.3,
    "wedge": 0.5,
    "ring": 0.7,
    "line": 1.0,
}
"""Formation code of each prototype (DESIGN §2.1)."""

MAX_PLANES: Final = 40
"""Planes a compiled program accepts; regions with more are trimmed to the nearest."""


def prototype_offsets(name: str, n: int) -> NDArray[np.float64]:
    """Unit-spaced slot offsets ``(n, 2)`` of prototype ``name``, centred on their mean.

    The nearest two slots are exactly 1 apart (for ``n ≥ 2``).
    """
    if n < 1:
        raise ValueError(f"a formation needs at least one drone, got {n}")
    if name == "column":
        pts = np.stack([-np.arange(n, dtype=np.float64), np.zeros(n)], axis=1)
    elif name == "line":
        pts = np.stack([np.zeros(n), np.arange(n, dtype=np.float64)], axis=1)
    elif name == "wedge":
        pts = np.zeros((n, 2))
        for i in range(1, n):
            rank, side = (i + 1) // 2, 1.0 if i % 2 else -1.0
            pts[i] = (-rank * math.sqrt(0.5), side * rank * math.sqrt(0.5))
    elif name == "diamond":
        r = math.ceil(math.sqrt(n)) + 1
        ij = np.array([(i, j) for i in range(-r, r + 1) for j in range(-r, r + 1)], float)
        key = np.abs(ij).sum(axis=1) * 10.0 + np.arctan2(ij[:, 1], ij[:, 0])
        pts = ij[np.argsort(key, kind="stable")[:n]]
    elif name == "ring":
        if n == 1:
            pts = np.zeros((1, 2))
        else:
            radius = 0.5 / math.sin(math.pi / n) if n > 2 else 0.5
            ang = np.arange(n) * 2.0 * math.pi / n
            pts = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    else:
        raise ValueError(f"unknown prototype {name!r}; known: {tuple(PROTOTYPE_CODES)}")
    return np.asarray(pts - pts.mean(axis=0), dtype=np.float64)


def nearest_prototype(code: float) -> str:
    """The prototype whose code is closest to ``code``."""
    return min(PROTOTYPE_CODES, key=lambda k: abs(PROTOTYPE_CODES[k] - code))


@dataclass(frozen=True, eq=False)
class Placement:
    """A solved formation: world slots, scale and loss.

    Attributes:
        prototype: prototype name.
        center_m: ``(2,)`` formation centre, world xy.
        scale_m: slot spacing, metres.
        slots_m: ``(n, 2)`` world slot positions.
        loss: objective value including the formation-code term.
    """

    prototype: str
    center_m: NDArray[np.float64]
    scale_m: float
    slots_m: NDArray[np.float64]
    loss: float


class FormationAdjuster:
    """One compiled cvxpy program per prototype for ``n`` drones (not thread-safe;
    one per mission)."""

    def __init__(self, n: int, *, scale_weight: float = 1.0, code_weight_m2: float = 400.0) -> None:
        self.n = n
        self.code_weight_m2 = code_weight_m2
        self._offsets = {k: prototype_offsets(k, n) for k in PROTOTYPE_CODES}
        # s ≥ inner > 0, so per plane only the slot reaching furthest matters:
        # a_iᵀ c + s max_j a_iᵀ R o_j ≤ b_i − safety (m constraints for any n).
        self._A = cp.Parameter((MAX_PLANES, 2))
        self._G = cp.Parameter(MAX_PLANES)
        self._h = cp.Parameter(MAX_PLANES)
        self._p = cp.Parameter(2)
        self._inner = cp.Parameter(nonneg=True)
        self._c = cp.Variable(2)
        self._s = cp.Variable()
        objective = cp.sum_squares(self._c - self._p) + scale_weight * cp.square(
            self._s - self._inner
        )
        constraints = [
            self._A @ self._c + cp.multiply(self._G, self._s) <= self._h,
            self._s >= self._inner,
        ]
        self._problem = cp.Problem(cp.Minimize(objective), constraints)
        assert self._problem.is_dpp()
        self._compile()

    def _compile(self) -> None:
        """Solve once with placeholder values, so cvxpy compiles the parametrised program
        here (tens of milliseconds) instead of at the first decision point."""
        self._A.value = np.zeros((MAX_PLANES, 2))
        self._G.value = np.zeros(MAX_PLANES)
        self._h.value = np.ones(MAX_PLANES)
        self._p.value = np.zeros(2)
        self._inner.value = 1.0
        self._problem.solve(solver=cp.CLARABEL)

    def place(
        self,
        prototype: str,
        region: ConvexRegion,
        *,
        path_point_m: NDArray[np.float64],
        heading_rad: float,
        inner_m: float,
        safety_m: float,
        preferred_code: float,
    ) -> Placement | None:
        """Solve the program of ``prototype``; ``None`` when it is infeasible."""
        A, b = _trim(region, path_point_m)
        m = len(b)
        rot = np.array(
            [
                [math.cos(heading_rad), -math.sin(heading_rad)],
                [math.sin(heading_rad), math.cos(heading_rad)],
            ]
        )
        world_offsets = self._offsets[prototype] @ rot.T  # (n, 2)
        A_full = np.zeros((MAX_PLANES, 2))
        G_full = np.zeros(MAX_PLANES)
        h_full = np.ones(MAX_PLANES)
        A_full[:m] = A
        G_full[:m] = (A @ world_offsets.T).max(axis=1)
        h_full[:m] = b - safety_m
        self._A.value = A_full
        self._G.value = G_full
        self._h.value = h_full
        self._p.value = np.asarray(path_point_m, dtype=np.float64)[:2]
        self._inner.value = float(inner_m)
        try:
            self._problem.solve(solver=cp.CLARABEL)
        except cp.SolverError:
            return None
        if self._problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return None
        c = np.asarray(self._c.value, dtype=np.float64)
        s = float(self._s.value)
        slots = c + s * world_offsets
        if not np.all(slots @ A.T <= b - safety_m + 1e-4):
            return None
        code = PROTOTYPE_CODES[prototype]
        loss = float(self._problem.value) + self.code_weight_m2 * (code - preferred_code) ** 2
        return Placement(prototype=prototype, center_m=c, scale_m=s, slots_m=slots, loss=loss)

    def best(
        self,
        region: ConvexRegion,
        *,
        path_point_m: NDArray[np.float64],
        heading_rad: float,
        inner_m: float,
        safety_m: float,
        preferred_code: float,
        current: str | None = None,
        switch_margin_m2: float = 0.0,
        exhaustive: bool = False,
    ) -> Placement | None:
        """Algorithm 1's loop: the feasible prototype with the lowest loss, or ``None``.

        With ``current`` set, another prototype replaces it only when its loss is lower
        by more than ``switch_margin_m2`` (hysteresis, so that two near-equal prototypes
        do not alternate from one decision to the next).

        Every program's value is at least its formation-code term
        ``code_weight (code − preferred)²``, so prototypes are tried in order of that
        bound and a prototype whose bound cannot beat the best loss found is not
        solved (branch and bound; the result is the one of solving all five, which
        ``exhaustive=True`` does).
        """

        def bound(name: str) -> float:
            return self.code_weight_m2 * (PROTOTYPE_CODES[name] - preferred_code) ** 2

        order = sorted(PROTOTYPE_CODES, key=bound)
        if current in PROTOTYPE_CODES:
            order.remove(current)
            order.insert(0, current)
        best: Placement | None = None
        kept: Placement | None = None
        for name in order:
            # a challenger must beat the best so far, and the kept prototype by the margin
            target = min(
                best.loss if best is not None else np.inf,
                kept.loss - switch_margin_m2 if kept is not None else np.inf,
            )
            if not exhaustive and bound(name) >= target:
                continue
            placed = self.place(
                name,
                region,
                path_point_m=path_point_m,
                heading_rad=heading_rad,
                inner_m=inner_m,
                safety_m=safety_m,
                preferred_code=preferred_code,
            )
            if placed is None:
                continue
            if name == current:
                kept = placed
            if best is None or placed.loss < best.loss:
                best = placed
        if best is not None and kept is not None and kept.loss <= best.loss + switch_margin_m2:
            return kept
        return best


def _trim(
    region: ConvexRegion, point_m: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """At most :data:`MAX_PLANES` planes; dropping far planes only enlarges the set, so the
    trimmed set keeps the nearest and callers re-check slots against every plane."""
    A, b = region.A, region.b
    if len(b) <= MAX_PLANES:
        return A, b
    keep = np.argsort(b - A @ np.asarray(point_m)[:2])[:MAX_PLANES]
    return A[keep], b[keep]


def assign_slots(
    positions_m: NDArray[np.float64], slots_m: NDArray[np.float64]
) -> NDArray[np.int64]:
    """Hungarian assignment: ``perm (n,)`` with drone ``i`` flying to slot ``perm[i]``,
    minimising the sum of squared distances (positions and slots ``(n, 2|3)``)."""
    cost = np.sum((positions_m[:, None, :2] - slots_m[None, :, :2]) ** 2, axis=2)
    rows, cols = linear_sum_assignment(cost)
    perm = np.empty(len(rows), dtype=np.int64)
    perm[rows] = cols
    return perm
