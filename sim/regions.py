"""Largest obstacle-free convex region in 2D by IRIS (Deits & Tedrake 2015; DESIGN §2.5).

IRIS alternates two steps until the ellipsoid's area grows by less than 2 %:

1. *separating hyperplanes*: in the coordinates of the current ellipsoid
   ``E = {C u + d : ‖u‖ ≤ 1}`` take the obstacle closest to the centre, put the
   plane tangent to the scaled ellipsoid through its closest point, drop every
   obstacle that lies wholly beyond that plane, repeat;
2. *maximum-volume inscribed ellipsoid* of the polytope ``{x : A x ≤ b}``:
   ``max log det C  s.t.  ‖C a_i‖ + a_iᵀ d ≤ b_i``.

Step 2 is a 5-variable convex program, solved here by a path-following Newton
method on its self-concordant barrier with analytic derivatives and warm starts
(about ten Newton steps, well under a millisecond), to 3 % in area;
:mod:`sim.regions_reference` solves the same program with cvxpy, rebuilt every
iteration, for comparison. If a new polytope would lose the seed, the previous
region is returned (IRIS's "require containment").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from sim.geometry2d import inside_convex, pack_obstacles, polygon_area, polytope_vertices

Bounds = tuple[float, float, float, float]
__all__ = [
    "ConvexRegion",
    "bounds_region",
    "inscribed_ellipsoid",
    "iris",
    "largest_free_region",
    "pack_obstacles",
    "polygon_area",
    "polytope_vertices",
    "separating_planes",
]

EllipsoidSolver = Callable[
    [NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    tuple[NDArray[np.float64], NDArray[np.float64]],
]

GROWTH_TOL = 0.02
"""Stop when the ellipsoid area grows by less than this fraction (DESIGN §2.5)."""
MAX_ITERATIONS = 12


@dataclass(frozen=True, eq=False)
class ConvexRegion:
    """An obstacle-free convex region and its inscribed ellipsoid (world xy, metres).

    Attributes:
        A: ``(m, 2)`` unit outward normals; the polytope is ``{x : A x ≤ b}``.
        b: ``(m,)`` offsets, metres.
        C: ``(2, 2)`` symmetric positive definite ellipsoid shape, metres.
        d: ``(2,)`` ellipsoid centre; the ellipsoid is ``{C u + d : ‖u‖ ≤ 1}``.
        iterations: IRIS iterations run.
    """

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    C: NDArray[np.float64]
    d: NDArray[np.float64]
    iterations: int = 0

    def contains(self, points: NDArray[np.float64], *, margin_m: float = 0.0) -> NDArray[np.bool_]:
        """Whether each point ``(n, 2)`` lies inside the polytope shrunk by ``margin_m``."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.asarray(np.all(pts @ self.A.T <= self.b + 1e-9 - margin_m, axis=1))

    def vertices(self) -> NDArray[np.float64]:
        """``(k, 2)`` polygon vertices, counter-clockwise."""
        return polytope_vertices(self.A, self.b)

    @cached_property
    def _area_m2(self) -> float:
        return polygon_area(self.vertices())

    def area_m2(self) -> float:
        """Area of the polytope, square metres (computed once)."""
        return self._area_m2

    @property
    def ellipse_area_m2(self) -> float:
        return float(np.pi * abs(np.linalg.det(self.C)))


def bounds_halfspaces(bounds: Bounds) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    xmin, ymin, xmax, ymax = bounds
    A = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    return A, np.array([xmax, ymax, -xmin, -ymin])


def _check_inputs(seed: NDArray[np.float64], bounds: Bounds) -> NDArray[np.float64]:
    s = np.asarray(seed, dtype=np.float64).reshape(-1)
    if s.shape != (2,) or not np.all(np.isfinite(s)):
        raise ValueError(f"seed must be a finite (2,) point, got {seed!r}")
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    if not (np.isfinite([xmin, ymin, xmax, ymax]).all() and xmin < xmax and ymin < ymax):
        raise ValueError(f"bounds must be finite (xmin, ymin, xmax, ymax), got {bounds!r}")
    if not (xmin < s[0] < xmax and ymin < s[1] < ymax):
        raise ValueError(f"seed {tuple(s)} is outside bounds {bounds}")
    return s


def bounds_region(seed: NDArray[np.float64], bounds: Bounds) -> ConvexRegion:
    """The region of an obstacle-free window: the bounds box and its inscribed ellipse."""
    s = _check_inputs(seed, bounds)
    A, b = bounds_halfspaces(bounds)
    xmin, ymin, xmax, ymax = bounds
    C = np.diag([(xmax - xmin) / 2.0, (ymax - ymin) / 2.0])
    d = np.array([(xmin + xmax) / 2.0, (ymin + ymax) / 2.0])
    del s
    return ConvexRegion(A=A, b=b, C=C, d=d, iterations=0)


def separating_planes(
    packed: NDArray[np.float64],
    C: NDArray[np.float64],
    d: NDArray[np.float64],
    bounds: Bounds,
    *,
    edges: NDArray[np.float64] | None = None,
    batch: int = 16,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """IRIS step 1: unit-normal half-planes ``(A, b)`` excluding every obstacle and the outside
    of ``bounds``, tangent to scaled copies of the ellipsoid ``(C, d)``.

    In ellipsoid coordinates ``y = C⁻¹(x − d)`` the closest point ``y*`` of each obstacle
    gives the plane ``{y : y·y* = |y*|²}``; obstacles are taken nearest first and
    every obstacle wholly beyond a chosen plane is dropped. The exclusion tests for
    the next ``batch`` candidates are one matrix product. ``edges`` (``(n, k, 2)``,
    next vertex minus vertex) may be passed precomputed.
    """
    n, k, _ = packed.shape
    Cinv = np.linalg.inv(C)
    (c00, c01), (c10, c11) = Cinv.tolist()
    if edges is None:
        edges = np.roll(packed, -1, axis=1) - packed
    # component arrays: einsum over a trailing axis of 2 is slower than plain products
    px, py = packed[..., 0] - d[0], packed[..., 1] - d[1]
    yx, yy = c00 * px + c01 * py, c10 * px + c11 * py
    ex0, ey0 = edges[..., 0], edges[..., 1]
    ex, ey = c00 * ex0 + c01 * ey0, c10 * ex0 + c11 * ey0
    ee = np.maximum(ex * ex + ey * ey, 1e-18)
    t = np.minimum(np.maximum(-(yx * ex + yy * ey) / ee, 0.0), 1.0)
    nx, ny = yx + t * ex, yy + t * ey
    dist2 = nx * nx + ny * ny
    best = np.argmin(dist2, axis=1)
    rows = np.arange(n)
    y_star = np.stack([nx[rows, best], ny[rows, best]], axis=1)  # (n, 2)
    r2 = dist2[rows, best]
    if np.any(r2 < 1e-24):
        raise ValueError("the seed touches an obstacle")
    y_flat = np.stack([yx.ravel(), yy.ravel()], axis=1)
    order = np.argsort(r2)
    alive = np.ones(n, dtype=bool)
    chosen: list[int] = []
    for start in range(0, n, batch):
        cand = order[start : start + batch]
        cand = cand[alive[cand]]
        if len(cand) == 0:
            continue
        # beyond[j, c]: every vertex of obstacle j lies beyond the plane of candidate c
        proj = (y_flat @ y_star[cand].T).reshape(n, k, len(cand)).min(axis=1)
        beyond = proj >= r2[cand] * (1.0 - 1e-12)
        for c_pos, i in enumerate(cand.tolist()):
            if not alive[i]:
                continue
            chosen.append(i)
            alive &= ~beyond[:, c_pos]
            alive[i] = False
        if not alive.any():
            break
    ys = y_star[chosen]
    a_raw = ys @ Cinv  # rows Cinv.T @ y*
    norm = np.linalg.norm(a_raw, axis=1)
    A_rows = a_raw / norm[:, None]
    b_rows = A_rows @ d + r2[chosen] / norm
    Ab, bb = bounds_halfspaces(bounds)
    A = np.vstack([A_rows.reshape(-1, 2), Ab])
    b = np.concatenate([b_rows, bb])
    return A, b


def inscribed_ellipsoid(
    A: NDArray[np.float64],
    b: NDArray[np.float64],
    C0: NDArray[np.float64],
    d0: NDArray[np.float64],
    *,
    gap_tol: float = 0.03,
    max_newton: int = 60,
    t_factor: float = 10.0,
    warm_gap: float = 0.025,
    cold_gap: float = 0.25,
    final_tol: float = 1e-2,
    line_search: int = 3,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """IRIS step 2: maximum-area ellipse ``{C u + d}`` inside ``{x : A x ≤ b}``.

    Path-following barrier method on ``z = (C11, C12, C22, d1, d2)``: minimise
    ``t (−log det C) − Σ log((b_i − a_iᵀ d)² − ‖C a_i‖²)``, i.e. the self-concordant
    second-order-cone barrier of ``‖C a_i‖ ≤ b_i − a_iᵀ d``, by Newton steps with
    analytic gradient and Hessian. A step is the longest of ``line_search`` lengths
    (1, 0.3, 0.09, …) that passes an Armijo test, else the damped step
    ``1 / (1 + λ)`` (``λ`` the Newton decrement) that self-concordance guarantees to
    stay feasible and decrease. Between stages ``t`` grows by ``t_factor`` with a
    predictor step along the central path, until the duality gap ``ν / t``
    (``ν = 2m + 2``) is below ``gap_tol`` in log det, so the area is within about
    ``gap_tol`` relative of the optimum. The start ``(C0, d0)`` is rescaled to 90 % of
    its largest feasible copy; a warm start (scale < 2, the previous IRIS ellipse)
    begins at gap ``warm_gap``, a cold one at ``cold_gap``. ``d0`` must be inside.
    """
    m = len(b)
    A = np.ascontiguousarray(A, dtype=np.float64)
    slack0 = b - A @ d0
    if np.any(slack0 <= 0.0):
        raise ValueError("the ellipsoid centre is outside the polytope")
    reach = np.linalg.norm(A @ C0, axis=1)
    sigma = 0.9 * float(np.min(slack0 / np.maximum(reach, 1e-12)))
    Cs = 0.5 * (C0 + C0.T) * sigma
    z = np.array([Cs[0, 0], Cs[0, 1], Cs[1, 1], d0[0], d0[1]])
    a1, a2 = A[:, 0], A[:, 1]
    # Per plane, q = (w1, w2, r) = L z + (0, 0, b) with (w1, w2) = C a and r = b − aᵀd, and
    # φ = r² − ‖C a‖² = qᵀ S q with S = diag(−1, −1, 1): ∇φ = 2 Lᵀ S q, ∇²φ = 2 Lᵀ S L.
    zero = np.zeros(m)
    L = np.stack(
        [
            np.stack([a1, a2, zero, zero, zero], axis=1),
            np.stack([zero, a1, a2, zero, zero], axis=1),
            np.stack([zero, zero, zero, -a1, -a2], axis=1),
        ],
        axis=1,
    )  # (m, 3, 5)
    L_flat = L.reshape(3 * m, 5)
    S = np.array([-1.0, -1.0, 1.0])
    q0 = np.zeros((m, 3))
    q0[:, 2] = b
    hess_phi = (2.0 * np.einsum("mjk,j,mjl->mkl", L, S, L)).reshape(m, 25)
    LS2 = 2.0 * L * S[None, :, None]  # (m, 3, 5): ∇φ = einsum(LS2, q)
    hess_det = np.array([[0.0, 0.0, 1.0], [0.0, -2.0, 0.0], [1.0, 0.0, 0.0]])
    nu = 2.0 * m + 2.0

    def objective(zz: NDArray[np.float64], tt: float) -> float:
        dt_ = zz[0] * zz[2] - zz[1] * zz[1]
        qq = (L_flat @ zz).reshape(m, 3) + q0
        ph = (qq * qq) @ S
        if zz[0] <= 0.0 or dt_ <= 0.0 or ph.min() <= 0.0 or qq[:, 2].min() <= 0.0:
            return np.inf
        return float(-tt * np.log(dt_) - np.log(ph).sum())

    # a warm start (the previous IRIS ellipsoid, nearly touching) begins near the end
    # of the central path; a cold one (a small ball) at its start
    t = nu / (warm_gap if sigma < 2.0 else cold_gap)
    newton = 0
    while newton < max_newton:
        while newton < max_newton:
            newton += 1
            c1, c2, c3 = z[0], z[1], z[2]
            q = (L_flat @ z).reshape(m, 3) + q0
            inv = 1.0 / ((q * q) @ S)
            u = np.einsum("mjk,mj->mk", LS2, q) * inv[:, None]  # ∇φ / φ
            det = c1 * c3 - c2 * c2
            grad_det = np.array([c3, -2.0 * c2, c1])
            grad = -u.sum(axis=0)
            grad[:3] -= (t / det) * grad_det
            H = u.T @ u - (inv @ hess_phi).reshape(5, 5)
            H[:3, :3] += t * (grad_det[:, None] * grad_det[None, :] / (det * det) - hess_det / det)
            try:
                step = np.linalg.solve(H, -grad)
            except np.linalg.LinAlgError:
                break
            lam2 = float(-grad @ step)
            if lam2 < 1e-10:
                break
            lam = float(np.sqrt(lam2))
            if lam <= 0.25:
                z = z + step
            else:
                # the longest of a few step lengths that stays feasible and decreases
                # enough (Armijo), else the damped step 1 / (1 + λ) that
                # self-concordance guarantees
                f0 = float(-t * np.log(det) + np.log(inv).sum())  # objective at z, reused
                alpha = 1.0
                for _ in range(line_search):
                    if objective(z + alpha * step, t) <= f0 - 0.25 * alpha * lam2:
                        break
                    alpha *= 0.3
                else:
                    alpha = 1.0 / (1.0 + lam)
                z = z + alpha * step
            final = nu / t < gap_tol
            if lam2 < (final_tol if final else 0.1):
                break  # near enough to the central path at this t
        if nu / t < gap_tol:
            break
        # predictor: follow the tangent of the central path, dz/dt = −H⁻¹ ∇(−log det C),
        # to the next t (halving the jump until feasible); Newton then only corrects
        g_det = np.zeros(5)
        g_det[:3] = -grad_det / det
        try:
            tangent = np.linalg.solve(H, -g_det)
        except np.linalg.LinAlgError:
            tangent = np.zeros(5)
        jump = (t_factor - 1.0) * t
        t *= t_factor
        for _ in range(8):
            cand = z + jump * tangent
            if np.isfinite(objective(cand, t)):
                z = cand
                break
            jump *= 0.5
    C = np.array([[z[0], z[1]], [z[1], z[2]]])
    return C, z[3:].copy()


def iris(
    obstacles: Sequence[NDArray[np.float64]],
    seed: NDArray[np.float64],
    bounds: Bounds,
    *,
    ellipsoid_solver: EllipsoidSolver = inscribed_ellipsoid,
    growth_tol: float = GROWTH_TOL,
    max_iterations: int = MAX_ITERATIONS,
) -> ConvexRegion:
    """IRIS with an exchangeable ellipsoid step (see :func:`largest_free_region`)."""
    s = _check_inputs(seed, bounds)
    packed = pack_obstacles(obstacles)
    edges = np.roll(packed, -1, axis=1) - packed
    if inside_convex(packed, s, edges).any():
        raise ValueError(f"seed {tuple(s)} lies inside an obstacle")
    xmin, ymin, xmax, ymax = bounds
    r0 = 1e-3 * min(xmax - xmin, ymax - ymin)
    C, d = np.eye(2) * r0, s.copy()
    best: ConvexRegion | None = None
    area = np.pi * r0 * r0
    for it in range(1, max_iterations + 1):
        A, b = separating_planes(packed, C, d, bounds, edges=edges)
        if np.any(A @ s > b + 1e-9) and best is not None:
            return best  # IRIS "require containment": keep the last region holding the seed
        C_new, d_new = ellipsoid_solver(A, b, C, d)
        new_area = float(np.pi * abs(np.linalg.det(C_new)))
        best = ConvexRegion(A=A, b=b, C=C_new, d=d_new, iterations=it)
        if new_area < area * (1.0 + growth_tol):
            break
        C, d, area = C_new, d_new, new_area
    assert best is not None
    return best


def largest_free_region(
    obstacles: Sequence[NDArray[np.float64]], seed: NDArray[np.float64], bounds: Bounds
) -> ConvexRegion:
    """The largest obstacle-free convex region around ``seed`` (IRIS, 2D).

    Args:
        obstacles: convex obstacles, each a ``(k, 2)`` array of vertices (any order),
            world xy metres; at least one.
        seed: ``(2,)`` point the region grows from; it stays inside the region.
        bounds: ``(xmin, ymin, xmax, ymax)`` window; the region stays inside it.

    Raises:
        ValueError: the seed lies inside an obstacle or outside the bounds, the
            obstacle list is empty, or an input is malformed or not finite.
    """
    return iris(obstacles, seed, bounds)
