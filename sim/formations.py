"""Formation prototypes and the behaviour adjustment (docs/method.md §1, §5 step 3).

A prototype is a set of unit-spaced slot offsets in the formation frame (x along
the direction of travel, y to the left); scaled by ``s`` its nearest slots are
``s`` metres apart. For each prototype a small convex program places the
formation inside the free region shrunk by ``safety``::

    min_{c, s}  ‖c − p‖² + w_s (s − inner)²
    s.t.        a_iᵀ (c + s R o_j) ≤ b_i − safety   for every plane i and slot j
                s ≥ inner

with ``p`` the path point and ``R`` the heading rotation. The program is built
once with cvxpy parameters (DPP) and compiled once (:class:`CompiledProgram`): a
solve maps the parameter values through cvxpy's compiled affine maps to Clarabel's
data and calls Clarabel, without re-running cvxpy's canonicalisation.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Final

import clarabel as _clarabel  # type: ignore[import-not-found,import-untyped,unused-ignore]
import cvxpy as _cvxpy
import numpy as np
import scipy.sparse as sp
from cvxpy.lin_ops.lin_op import CONSTANT_ID
from cvxpy.reductions.solvers.conic_solvers import clarabel_conif as _clarabel_conif
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from sim.behaviour import FORMATION_PROTOTYPES
from sim.regions import ConvexRegion

cp: Any = _cvxpy  # cvxpy's own annotations are partial
clarabel: Any = _clarabel  # no annotations
clarabel_conif: Any = _clarabel_conif

PROTOTYPE_CODES: Final[dict[str, float]] = {p.name: p.code for p in FORMATION_PROTOTYPES}
"""Formation code of each prototype (:data:`sim.behaviour.FORMATION_PROTOTYPES`)."""

MAX_PLANES: Final = 40
"""Planes a compiled program accepts; regions with more are trimmed to the nearest."""
SOLVED_CACHE: Final = 32
"""Solutions a compiled program keeps by their exact parameter values."""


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


class CompiledProgram:
    """A DPP cvxpy problem compiled once for Clarabel, solved from parameter values.

    ``problem.solve()`` re-runs cvxpy's reduction chain on every call even for a DPP
    problem: it applies the parameters to its compiled affine maps through several
    scipy.sparse conversions and unpacks the result through every reduction, which for
    a small program costs several times the solve itself. Here the maps of cvxpy's
    compiled :class:`~cvxpy.reductions.dcp2cone.cone_matrix_stuffing.ParamConeProg` (the
    one ``problem.get_problem_data(CLARABEL)`` returns) are kept as dense arrays over a
    fixed sparsity pattern; :meth:`solve` multiplies them by the parameter vector, hands
    the result to Clarabel with cvxpy's settings and reads the variables at their
    columns. The data are those ``problem.solve(solver=CLARABEL, warm_start=False)``
    passes to Clarabel, so the solution is the same (``solve(..., reference=True)`` runs
    that for comparison).
    """

    def __init__(self, problem: Any) -> None:
        if not problem.is_dpp():
            raise ValueError("only DPP problems compile once")
        data, _, _ = problem.get_problem_data(cp.CLARABEL)
        prog = data[cp.settings.PARAM_PROB]
        if prog.lb_tensor is not None or prog.ub_tensor is not None:
            raise ValueError("variable bounds are not supported")
        self.problem = problem
        self._n = n = int(prog.x.size)
        self._param_size = int(prog.total_param_size)
        self._param_cols = {
            int(pid): (int(col), int(prog.param_id_to_size[pid]))
            for pid, col in prog.param_id_to_col.items()
            if pid != CONSTANT_ID
        }
        self._const_col = int(prog.param_id_to_col[CONSTANT_ID])
        self._var_cols = {int(vid): int(col) for vid, col in prog.var_id_to_col.items()}
        self._q_map = np.asarray(sp.csr_array(prog.q).toarray(), dtype=np.float64)  # (n+1, k+1)
        # constraint data [A b] as CSC values = map @ params; Clarabel takes −A, b
        prog.reduced_A.cache(False)
        indices, indptr, shape = prog.reduced_A.problem_data_index
        self._a_map = np.asarray(prog.reduced_A.reduced_mat.toarray(), dtype=np.float64)
        self._m = m = int(shape[0])
        self._a_nnz = int(indptr[n])
        # Clarabel copies its inputs, so one CSC matrix per program has its values
        # overwritten at every solve (the pattern is fixed)
        self._A = sp.csc_array(
            (np.zeros(self._a_nnz), indices[: self._a_nnz], indptr[: n + 1]), shape=(m, n)
        )
        self._b_rows = np.asarray(indices[self._a_nnz :], dtype=np.int64)
        # the quadratic objective's upper triangle (Clarabel reads only that); None: P
        # does not depend on the parameters
        self._p_map: NDArray[np.float64] | None = None
        self._p_keep = np.zeros(0, dtype=bool)
        self._P = sp.csc_array((n, n))
        if prog.P is not None:
            prog.reduced_P.cache(False)
            p_indices, p_indptr, _ = prog.reduced_P.problem_data_index
            p_cols = np.repeat(np.arange(n), np.diff(p_indptr))
            self._p_keep = np.asarray(p_indices <= p_cols)
            p_map = np.asarray(prog.reduced_P.reduced_mat.toarray(), dtype=np.float64)
            counts = np.bincount(p_cols[self._p_keep], minlength=n)
            self._P = sp.csc_array(
                (
                    p_map[self._p_keep, self._const_col],
                    p_indices[self._p_keep],
                    np.concatenate([[0], np.cumsum(counts)]),
                ),
                shape=(n, n),
            )
            others = np.delete(p_map, self._const_col, axis=1)
            if np.any(others):
                self._p_map = p_map
        self._cones = clarabel_conif.dims_to_solver_cones(data[clarabel_conif.ConicSolver.DIMS])
        self._settings = clarabel_conif.CLARABEL.parse_solver_opts(False, {})
        self._status = dict(clarabel_conif.CLARABEL.STATUS_MAP)
        self.status: str = "unsolved"
        self.value = math.nan
        self._x = np.zeros(n)
        # the latest solves by exact parameter vector (a swarm that waits for its
        # formation repeats a decision's programs); a solve is deterministic
        self._solved: OrderedDict[bytes, tuple[str, float, NDArray[np.float64]]] = OrderedDict()

    def solve(
        self, values: dict[Any, NDArray[np.float64] | float], *, reference: bool = False
    ) -> str:
        """Solve with ``values`` (cvxpy Parameter → value) for every parameter; returns the
        cvxpy status (``cp.OPTIMAL`` …), also kept in :attr:`status`, with the optimal
        value in :attr:`value` and the variables through :meth:`variable`.

        ``reference=True`` solves through ``problem.solve(solver=CLARABEL,
        warm_start=False)`` instead (the slow path this one replaces; for comparison).
        """
        vec = np.zeros(self._param_size + 1)
        for param, value in values.items():
            col, size = self._param_cols[param.id]
            flat = np.asarray(value, dtype=np.float64).ravel(order="F")
            if flat.size != size:
                raise ValueError(f"parameter {param.name()} needs {size} values, got {flat.size}")
            vec[col : col + size] = flat
        if len(values) != len(self._param_cols):
            raise ValueError("every parameter needs a value")
        if reference:
            return self._reference_solve(values)
        vec[self._const_col] = 1.0
        key = vec.tobytes()
        cached = self._solved.get(key)
        if cached is not None:  # these exact parameters were solved lately
            self._solved.move_to_end(key)
            self.status, self.value, self._x = cached
            return self.status
        qd = self._q_map @ vec
        a_vals = self._a_map @ vec
        np.negative(a_vals[: self._a_nnz], out=self._A.data)
        b = np.zeros(self._m)
        b[self._b_rows] = a_vals[self._a_nnz :]
        if self._p_map is not None:
            self._P.data[:] = (self._p_map @ vec)[self._p_keep]
        solver = clarabel.DefaultSolver(self._P, qd[:-1], self._A, b, self._cones, self._settings)
        solution = solver.solve()
        self.status = str(self._status.get(str(solution.status), cp.SOLVER_ERROR))
        if self.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            self._x = np.asarray(solution.x, dtype=np.float64)
            self.value = float(solution.obj_val) + float(qd[-1])
        else:
            self.value = math.nan
            self._x = np.full(self._n, np.nan)
        self._solved[key] = (self.status, self.value, self._x)
        if len(self._solved) > SOLVED_CACHE:
            self._solved.popitem(last=False)
        return self.status

    def _reference_solve(self, values: dict[Any, NDArray[np.float64] | float]) -> str:
        for param, value in values.items():
            param.value = value
        self._x = np.full(self._n, np.nan)
        self.value = math.nan
        try:
            self.problem.solve(solver=cp.CLARABEL, warm_start=False)
        except cp.SolverError:
            self.status = str(cp.SOLVER_ERROR)
            return self.status
        self.status = str(self.problem.status)
        if self.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            self.value = float(self.problem.value)
            for var in self.problem.variables():
                col = self._var_cols[var.id]
                self._x[col : col + var.size] = np.ravel(var.value, order="F")
        return self.status

    def variable(self, var: Any) -> NDArray[np.float64]:
        """The value of ``var`` in the last solve (cvxpy's shape, column-major)."""
        col = self._var_cols[var.id]
        flat = self._x[col : col + var.size]
        return np.array(flat.reshape(var.shape, order="F"), dtype=np.float64)  # a copy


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
        self._program = CompiledProgram(self._problem)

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
        reference: bool = False,
    ) -> Placement | None:
        """Solve the program of ``prototype``; ``None`` when it is infeasible.

        ``reference=True`` solves with a plain ``problem.solve()`` (see
        :meth:`CompiledProgram.solve`), for comparison.
        """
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
        program = self._program
        status = program.solve(
            {
                self._A: A_full,
                self._G: G_full,
                self._h: h_full,
                self._p: np.asarray(path_point_m, dtype=np.float64)[:2],
                self._inner: float(inner_m),
            },
            reference=reference,
        )
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return None
        c = program.variable(self._c)
        s = float(program.variable(self._s))
        slots = c + s * world_offsets
        if not np.all(slots @ A.T <= b - safety_m + 1e-4):
            return None
        code = PROTOTYPE_CODES[prototype]
        loss = program.value + self.code_weight_m2 * (code - preferred_code) ** 2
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
