"""IRIS written the plain way, as the benchmark's reference (not for the hot path).

The maximum-volume inscribed ellipsoid is the textbook cvxpy program, rebuilt at
every IRIS iteration and solved with cvxpy's default solver:
``max log det C  s.t.  ‖C a_i‖₂ + a_iᵀ d ≤ b_i,  C ⪰ 0``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cvxpy as _cvxpy
import numpy as np
from numpy.typing import NDArray

from sim.regions import Bounds, ConvexRegion, iris

cp: Any = _cvxpy  # cvxpy's own annotations are partial


def cvxpy_inscribed_ellipsoid(
    A: NDArray[np.float64],
    b: NDArray[np.float64],
    C0: NDArray[np.float64],
    d0: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Maximum-area ellipse in ``{x : A x ≤ b}`` by a freshly built cvxpy problem."""
    del C0, d0  # the plain formulation does not warm start
    C = cp.Variable((2, 2), PSD=True)
    d = cp.Variable(2)
    constraints = [cp.norm(C @ A[i], 2) + A[i] @ d <= b[i] for i in range(len(b))]
    problem = cp.Problem(cp.Maximize(cp.log_det(C)), constraints)
    problem.solve()
    if C.value is None or d.value is None:
        raise RuntimeError(f"reference ellipsoid solve failed: {problem.status}")
    Cv = np.asarray(C.value, dtype=np.float64)
    return 0.5 * (Cv + Cv.T), np.asarray(d.value, dtype=np.float64)


def reference_free_region(
    obstacles: Sequence[NDArray[np.float64]], seed: NDArray[np.float64], bounds: Bounds
) -> ConvexRegion:
    """Same contract as :func:`sim.regions.largest_free_region`, cvxpy ellipsoid step."""
    return iris(obstacles, seed, bounds, ellipsoid_solver=cvxpy_inscribed_ellipsoid)
