"""Largest obstacle-free convex region in 2D by IRIS (Deits & Tedrake 2015; docs/method.md §5).

IRIS alternates two steps until the ellipsoid's area grows by less than 2 %:

1. *separating hyperplanes*: in the coordinates of the current ellipsoid
   ``E = {C u + d : ‖u‖ ≤ 1}`` take the obstacle closest to the centre, put the
   plane tangent to the scaled ellipsoid through its closest point, drop every
   obstacle that lies wholly beyond that plane, repeat;
2. *maximum-volume inscribed ellipsoid* of the polytope ``{x : A x ≤ b}``:
   ``max log det C  s.t.  ‖C a_i‖ + a_iᵀ d ≤ b_i``.

Step 2 is a 5-variable convex program, solved here by a path-following Newton
method on its self-concordant barrier with analytic derivatives and warm starts
(about five Newton steps) to a loose duality gap, then a first-order
extrapolation of the central path to its end, to about 1 % in area;
:mod:`sim.regions_reference` solves the same program with cvxpy, rebuilt every
iteration, for comparison. If a new polytope would lose the seed, the previous
region is returned (IRIS's "require containment").

Step 1 works on all obstacles at once: their vertices as one ``(2, k + 1, n)``
array (:func:`sim.geometry2d.pack_rings`), closest points in ellipsoid
coordinates in a few whole-array operations, and the exclusion tests of the next
few candidate planes as one matrix product.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from sim.geometry2d import (
    inside_convex,
    pack_obstacles,
    pack_rings,
    polygon_area,
    polytope_vertices,
)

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
"""Stop when the ellipsoid area grows by less than this fraction (docs/method.md §5)."""
MAX_ITERATIONS = 12
ELLIPSE_GAP = 0.25
"""Barrier duality gap at which the ellipse step leaves the central path for its end game
(that central point is about 5 % below the optimal area, the extrapolated one about 1 %)."""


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


_BOUNDS_A = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


def bounds_halfspaces(bounds: Bounds) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    xmin, ymin, xmax, ymax = bounds
    return _BOUNDS_A.copy(), np.array([xmax, ymax, -xmin, -ymin])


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
    ring: NDArray[np.float64],
    C: NDArray[np.float64],
    d: NDArray[np.float64],
    bounds: Bounds,
    *,
    batch: int = 8,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """IRIS step 1: unit-normal half-planes ``(A, b)`` excluding every obstacle and the outside
    of ``bounds``, tangent to scaled copies of the ellipsoid ``(C, d)``.

    ``ring`` holds the obstacles as :func:`sim.geometry2d.pack_rings` lays them out,
    ``(2, k + 1, n)``. In ellipsoid coordinates ``y = C⁻¹(x − d)`` the closest point
    ``y*`` of each obstacle gives the plane ``{y : y·y* = |y*|²}``; obstacles are taken
    nearest first and every obstacle wholly beyond a chosen plane is dropped. The
    exclusion tests for the next ``batch`` candidates are one matrix product, after
    which the dropped obstacles are compacted away.
    """
    _, k1, n = ring.shape
    M = _inverse_2x2(C)
    # every vertex in ellipsoid coordinates, one product: y[axis, vertex, obstacle]
    y = (M @ ring.reshape(2, -1)).reshape(2, k1, n)
    y -= (M @ d)[:, None, None]
    v = y[:, :-1]
    e = y[:, 1:] - v
    ee = e[0] * e[0] + e[1] * e[1]
    # closest point of each edge to the origin, v + s e with s in [0, 1]
    s = np.minimum(np.maximum(-(v[0] * e[0] + v[1] * e[1]) / np.maximum(ee, 1e-18), 0.0), 1.0)
    near = v + s * e
    dist2 = near[0] * near[0] + near[1] * near[1]
    r2 = dist2.min(axis=0)
    if r2.min() < 1e-24:
        raise ValueError("the seed touches an obstacle")
    # candidates nearest first (ids), their vertex columns in verts (cols); the
    # dropped ones are compacted away after every batch
    ids = np.argsort(r2)
    cols, verts = ids, v
    chosen: list[int] = []
    while True:
        head = ids[:batch]
        y_head = near[:, dist2[:, head].argmin(axis=0), head]  # (2, c) closest points
        # keep[j, o]: some vertex of obstacle o lies on the near side of candidate j's plane
        proj = (y_head.T @ verts.reshape(2, -1)).reshape(len(head), k1 - 1, -1).min(axis=1)
        keep = proj < r2[head, None] * (1.0 - 1e-12)
        alive = np.ones(verts.shape[2], dtype=bool)
        for j, (i, col) in enumerate(zip(head.tolist(), cols[:batch].tolist(), strict=True)):
            if alive[col]:
                chosen.append(i)
                alive &= keep[j]
                alive[col] = False
        if not alive.any():
            break
        survive = alive[cols]
        ids, verts = ids[survive], verts[:, :, cols[survive]]
        cols = np.arange(len(ids))
    ys = near[:, dist2[:, chosen].argmin(axis=0), chosen]
    a_raw = M.T @ ys  # (2, p): the normals Cinvᵀ y*
    norm = np.sqrt(a_raw[0] * a_raw[0] + a_raw[1] * a_raw[1])
    A_rows = (a_raw / norm).T
    xmin, ymin, xmax, ymax = bounds
    A = np.concatenate((A_rows, _BOUNDS_A))
    b = np.concatenate((A_rows @ d + r2[chosen] / norm, (xmax, ymax, -xmin, -ymin)))
    return A, b


def _inverse_2x2(C: NDArray[np.float64]) -> NDArray[np.float64]:
    (c00, c01), (c10, c11) = C.tolist()
    det = c00 * c11 - c01 * c10
    return np.array([[c11 / det, -c01 / det], [-c10 / det, c00 / det]])


# The barrier of the ellipse step, on z = (C11, C12, C22, d1, d2, 1): every term is
# −w_i log φ_i with φ_i = q_iᵀ S q_i, q_i = L_i z. Row 0 is det C = q₀ᵀ S q₀ (weight t),
# row i > 0 the plane ‖C a_i‖ ≤ b_i − a_iᵀ d, q_i = (C a_i, b_i − a_iᵀ d) (weight 1).
_S = np.array([-1.0, -1.0, 1.0])
_L_DET = np.array([[0.5, 0, -0.5, 0, 0, 0], [0, 1.0, 0, 0, 0, 0], [0.5, 0, 0.5, 0, 0, 0]])


def _plane_rows(A: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``L_i`` ``(m, 3, 6)`` of the planes ``a_i·x ≤ b_i``."""
    L = np.zeros((len(b), 3, 6))
    L[:, 0, 0] = L[:, 1, 1] = A[:, 0]
    L[:, 0, 1] = L[:, 1, 2] = A[:, 1]
    L[:, 2, 3:5] = -A
    L[:, 2, 5] = b
    return L


def _newton_blocks(L: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per row, the ``(13, 30)`` block mapping ``(q qᵀ / φ², 1 / φ, q / φ)`` to
    ``[H | −∇F]`` of ``−log φ``: ``H = ∇φ ∇φᵀ / φ² − ∇²φ / φ``, ``∇φ = J q``,
    ``∇²φ = J L`` with ``J = 2 (S L)ᵀ``."""
    J = 2.0 * L[:, :, :5] * _S[:, None]  # (r, 3, 5), rows of Jᵀ
    out = np.zeros((len(L), 13, 30))
    out[:, :9, :25] = (J[:, :, None, :, None] * J[:, None, :, None, :]).reshape(-1, 9, 25)
    out[:, 9, :25] = -np.einsum("rjk,rjl->rkl", J, L[:, :, :5]).reshape(-1, 25)
    out[:, 10:, 25:] = J
    return out


def _plane_bases() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A plane's block is a polynomial in ``a`` (no ``b``, no constant) and its ``L_i``
    linear in ``(a, b)``: ``[a1², a1 a2, a2², a1, a2] @ blocks`` (``(5, 13·30)``),
    ``[a1, a2, b] @ rows`` (``(3, 18)``)."""
    a = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 1.0]])
    B = _newton_blocks(_plane_rows(a, np.zeros(5))).reshape(5, -1)
    p, x = (B[0] + B[1]) / 2.0, (B[0] - B[1]) / 2.0  # a1², a1
    r, y = (B[2] + B[3]) / 2.0, (B[2] - B[3]) / 2.0  # a2², a2
    rows = _plane_rows(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 0.0, 1.0]))
    return np.stack([p, B[4] - p - r - x - y, r, x, y]), rows.reshape(3, 18)


_PLANE_BLOCKS, _PLANE_ROWS = _plane_bases()
_DET_BLOCK = _newton_blocks(_L_DET[None]).reshape(-1)
# trial lengths of a long Newton step, and fractions of a predictor jump
_STEPS = np.array([1.0, 0.7, 0.5, 0.35, 0.25, 0.17, 0.1, 0.05, 0.02])
_JUMPS = np.array([1.0, 0.5, 0.25, 0.125, 0.0625, 0.0])


def _powers(alphas: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(5, 2 g)``: ``(φ, lin, quad, r, dr) @ it`` = ``φ + α lin + α² quad`` then ``r + α dr``."""
    g = len(alphas)
    out = np.zeros((5, 2 * g))
    out[0, :g], out[1, :g], out[2, :g] = 1.0, alphas, alphas * alphas
    out[3, g:], out[4, g:] = 1.0, alphas
    return out


_STEP_POWERS, _JUMP_POWERS = _powers(_STEPS), _powers(_JUMPS)


def _along(
    q: NDArray[np.float64],
    phi: NDArray[np.float64],
    dq: NDArray[np.float64],
    powers: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Every ``φ_i`` (now ``phi``) at the trial lengths of ``powers`` along ``dq``
    (``(rows, g)``), and which lengths stay strictly inside every cone (``r_i > 0``,
    ``φ_i > 0``)."""
    coef = np.empty((len(q), 5))
    coef[:, 0] = phi
    coef[:, 1] = (q * dq) @ (2.0 * _S)
    coef[:, 2] = (dq * dq) @ _S
    coef[:, 3] = q[:, 2]
    coef[:, 4] = dq[:, 2]
    vals = coef @ powers
    g = powers.shape[1] // 2
    pos = np.asarray((vals > 0.0).all(axis=0))
    return vals[:, :g], pos[:g] & pos[g:]


def _det_gradient(q0: NDArray[np.float64]) -> NDArray[np.float64]:
    """``∇ log det C`` over ``(C11, C12, C22, d1, d2)`` from ``q₀ = L_det z``."""
    return (_DET_J.T @ q0) / float(q0 @ (_S * q0))


_DET_J = _DET_BLOCK.reshape(13, 30)[10:, 25:].copy()


def inscribed_ellipsoid(
    A: NDArray[np.float64],
    b: NDArray[np.float64],
    C0: NDArray[np.float64],
    d0: NDArray[np.float64],
    *,
    gap_tol: float = ELLIPSE_GAP,
    t_factor: float = 10.0,
    center_tol: float = 0.5,
    max_newton: int = 60,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """IRIS step 2: maximum-area ellipse ``{C u + d}`` inside ``{x : A x ≤ b}``.

    Path-following barrier method on ``z = (C11, C12, C22, d1, d2)``: minimise
    ``−t log det C − Σ log((b_i − a_iᵀ d)² − ‖C a_i‖²)``, i.e. the self-concordant
    second-order-cone barrier of ``‖C a_i‖ ≤ b_i − a_iᵀ d``, by Newton steps. Every
    term is ``−w_i log(q_iᵀ S q_i)`` with ``q_i`` affine in ``z`` and
    ``S = diag(−1, −1, 1)`` (``det C`` is one of them, weight ``t``), so Hessian and
    gradient are one matrix product per step. A long step is the best of a few
    lengths along the Newton direction, feasibility and objective of each in closed
    form (every ``q_iᵀ S q_i`` is a quadratic in the length). Newton stops at a
    squared decrement below ``center_tol``; then ``t`` grows by ``t_factor`` with a
    predictor step along the central path, until the duality gap ``ν / t``
    (``ν = 2m + 2``) is ``gap_tol``. That central point is about ``gap_tol / 5``
    below the optimum in area; the end game extrapolates the path to ``t → ∞`` to
    first order (``z(t) ≈ z* − κ / t``, so ``z* ≈ z + t dz/dt``) and shrinks that
    ellipse about its centre to 99.9 % of its largest copy inside when it pokes out,
    which leaves it within about 1 % (2 % at worst) of the optimum.

    The start is ``(C0, d0)`` scaled to 90 % of its largest copy inside, a cold start
    at gap ``max(0.25, gap_tol)``; if that largest copy is 1 to 2 times ``C0`` (the
    previous IRIS ellipse, which the new planes never cut), ``0.97 C0``, a warm start
    at ``gap_tol``. ``d0`` must be inside.
    """
    m = len(b)
    A = np.ascontiguousarray(A, dtype=np.float64)
    slack0 = b - A @ d0
    if slack0.min() <= 0.0:
        raise ValueError("the ellipsoid centre is outside the polytope")
    (c11, c12), (c21, c22) = C0.tolist()
    c12 = 0.5 * (c12 + c21)
    reach = np.sqrt(((A @ np.array([[c11, c12], [c12, c22]])) ** 2).sum(axis=1))
    sigma = float((slack0 / np.maximum(reach, 1e-300)).min())
    warm = 1.0 < sigma < 2.0
    scale = 0.97 if warm else 0.9 * sigma
    rows = m + 1
    # per plane, everything is a product of (a1², a1 a2, a2², a1, a2, b) with a basis
    feats = np.empty((m, 6))
    feats[:, 0:2] = A * A[:, :1]
    feats[:, 2] = A[:, 1] * A[:, 1]
    feats[:, 3:5] = A
    feats[:, 5] = b
    L3 = np.empty((rows, 18))
    L3[0] = _L_DET.reshape(-1)
    np.matmul(feats[:, 3:], _PLANE_ROWS, out=L3[1:])
    Lf = L3.reshape(3 * rows, 6)
    L5 = Lf[:, :5]
    blocks = np.empty((rows, 13 * 30))
    np.matmul(feats[:, :5], _PLANE_BLOCKS, out=blocks[1:])
    big = blocks.reshape(13 * rows, 30)
    # views made once: every Newton system is a few ufuncs into vec, one product into hg
    vec = np.empty((rows, 13))
    vec_flat, v_qq, v_q = vec.reshape(-1), vec[:, :9].reshape(rows, 3, 3), vec[:, 10:]
    v_inv, v_inv_col, v_q_col, v_q_row = vec[:, 9], vec[:, 9:10], v_q[:, :, None], v_q[:, None, :]
    hg = np.empty(30)
    H, rhs = hg[:25].reshape(5, 5), hg[25:]  # H and −∇F of the latest system
    wts = np.ones(rows)

    def system(z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``q`` and ``φ`` at ``z``; ``H`` and ``rhs`` filled in."""
        q = (Lf @ z).reshape(rows, 3)
        phi = (q * q) @ _S
        np.divide(1.0, phi, out=v_inv)
        np.multiply(q, v_inv_col, out=v_q)
        np.multiply(v_q_col, v_q_row, out=v_qq)
        np.matmul(vec_flat, big, out=hg)
        return q, phi

    (x0, y0) = d0.tolist()
    z = np.array([scale * c11, scale * c12, scale * c22, x0, y0, 1.0])
    nu = 2.0 * m + 2.0
    t, t_end = nu / (gap_tol if warm else max(0.25, gap_tol)), nu / gap_tol
    newton = 0
    while True:
        wts[0] = t
        blocks[0] = _DET_BLOCK * t
        while True:
            newton += 1
            q, phi = system(z)
            try:
                step = np.linalg.solve(H, rhs)
            except np.linalg.LinAlgError:
                break
            lam2 = float(rhs @ step)
            if lam2 <= 0.14:
                z[:5] += step  # λ ≤ 0.38: the full step stays inside and converges
            else:
                # the best of a few lengths that stay inside, else the damped step
                ph, ok = _along(q, phi, (L5 @ step).reshape(rows, 3), _STEP_POWERS)
                if ok.any():
                    f = np.where(ok, wts @ np.log(np.maximum(ph, 1e-300)), -np.inf)
                    z[:5] += _STEPS[int(np.argmax(f))] * step
                else:
                    z[:5] += step / (1.0 + np.sqrt(lam2))
            if lam2 < center_tol or newton >= max_newton:
                break  # near enough to the central path at this t
        if t >= t_end * (1.0 - 1e-12) or newton >= max_newton:
            break
        # predictor: follow the tangent of the central path, dz/dt = H⁻¹ ∇ log det C,
        # to the next t (the longest of a few fractions that stays inside); Newton
        # then only corrects
        q = (Lf @ z).reshape(rows, 3)
        phi = (q * q) @ _S
        t_next = min(t * t_factor, t_end)
        try:
            tangent = np.linalg.solve(H, _det_gradient(q[0])) * (t_next - t)
        except np.linalg.LinAlgError:
            tangent = np.zeros(5)
        _, ok = _along(q, phi, (L5 @ tangent).reshape(rows, 3), _JUMP_POWERS)
        z[:5] += _JUMPS[int(np.argmax(ok))] * tangent
        t = t_next
    C = np.array([[z[0], z[1]], [z[1], z[2]]])
    d = z[3:5].copy()
    # end game: the first-order extrapolation z + t dz/dt, shrunk until it fits
    q, _ = system(z)
    try:
        z[:5] += t * np.linalg.solve(H, _det_gradient(q[0]))
    except np.linalg.LinAlgError:
        return C, d
    # the planes' rows (C a_i, b_i − a_iᵀ d) give reach and slack, row 0 det C
    qe = (Lf @ z).reshape(rows, 3)
    det_e = float(qe[0] @ (_S * qe[0]))
    slack, reach = qe[1:, 2], np.sqrt(qe[1:, 0] ** 2 + qe[1:, 1] ** 2)
    if not (z[0] > 0.0 and det_e > 0.0 and slack.min() > 0.0):
        return C, d
    fit = min(1.0, 0.999 * float((slack / np.maximum(reach, 1e-300)).min()))
    if fit * fit * det_e <= C[0, 0] * C[1, 1] - C[0, 1] * C[0, 1]:
        return C, d  # no better than the central point
    return np.array([[z[0], z[1]], [z[1], z[2]]]) * fit, z[3:5].copy()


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
    ring = pack_rings(obstacles)
    if inside_convex(ring, s).any():
        raise ValueError(f"seed {tuple(s)} lies inside an obstacle")
    xmin, ymin, xmax, ymax = bounds
    r0 = 1e-3 * min(xmax - xmin, ymax - ymin)
    C, d = np.eye(2) * r0, s.copy()
    best: ConvexRegion | None = None
    area = np.pi * r0 * r0
    for it in range(1, max_iterations + 1):
        A, b = separating_planes(ring, C, d, bounds)
        if (A @ s > b + 1e-9).any() and best is not None:
            return best  # IRIS "require containment": keep the last region holding the seed
        C_new, d_new = ellipsoid_solver(A, b, C, d)
        new_area = np.pi * abs(float(C_new[0, 0] * C_new[1, 1] - C_new[0, 1] * C_new[1, 0]))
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
