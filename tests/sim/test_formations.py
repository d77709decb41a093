"""Formation prototypes, the adjustment programs and slot assignment."""

from __future__ import annotations

import itertools
import math
from typing import Any

import cvxpy
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.formations import (
    PROTOTYPE_CODES,
    CompiledProgram,
    FormationAdjuster,
    assign_slots,
    nearest_prototype,
    prototype_offsets,
)
from sim.regions import largest_free_region

pytestmark = pytest.mark.fast

SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


@pytest.mark.parametrize("name", list(PROTOTYPE_CODES))
@pytest.mark.parametrize("n", [2, 5, 9, 50])
def test_prototypes_are_unit_spaced_and_centred(name: str, n: int) -> None:
    offsets = prototype_offsets(name, n)
    d = np.linalg.norm(offsets[:, None] - offsets[None], axis=2) + np.eye(n) * 1e9
    assert d.min() == pytest.approx(1.0)
    assert np.allclose(offsets.mean(axis=0), 0.0)


def test_codes_and_nearest_prototype() -> None:
    assert PROTOTYPE_CODES == {
        "column": 0.0,
        "diamond": 0.3,
        "wedge": 0.5,
        "ring": 0.7,
        "line": 1.0,
    }
    assert nearest_prototype(0.95) == "line" and nearest_prototype(0.1) == "column"
    with pytest.raises(ValueError):
        prototype_offsets("star", 5)
    with pytest.raises(ValueError):
        prototype_offsets("line", 0)


ADJUSTER = FormationAdjuster(5)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 100_000), st.floats(2.0, 10.0), st.floats(1.0, 6.0), st.floats(0.0, 1.0))
def test_slots_lie_in_the_region_shrunk_by_safety(
    seed: int, inner: float, safety: float, code: float
) -> None:
    rng = np.random.default_rng(seed)
    obstacles = []
    while len(obstacles) < 25:
        c = rng.uniform(-60.0, 60.0, 2)
        if np.linalg.norm(c) > 12.0:
            obstacles.append(c + SQUARE * rng.uniform(1.0, 5.0, 2))
    region = largest_free_region(obstacles, np.zeros(2), (-60.0, -60.0, 60.0, 60.0))
    heading = float(rng.uniform(-np.pi, np.pi))
    for name in PROTOTYPE_CODES:
        placed = ADJUSTER.place(
            name,
            region,
            path_point_m=np.zeros(2),
            heading_rad=heading,
            inner_m=inner,
            safety_m=safety,
            preferred_code=code,
        )
        if placed is None:
            continue
        assert np.all(region.contains(placed.slots_m, margin_m=safety - 1e-4))
        d = np.linalg.norm(placed.slots_m[:, None] - placed.slots_m[None], axis=2)
        assert (d + np.eye(5) * 1e9).min() >= inner - 1e-4
    best = ADJUSTER.best(
        region,
        path_point_m=np.zeros(2),
        heading_rad=heading,
        inner_m=inner,
        safety_m=safety,
        preferred_code=code,
    )
    if best is not None:
        losses = [
            p.loss
            for name in PROTOTYPE_CODES
            if (
                p := ADJUSTER.place(
                    name,
                    region,
                    path_point_m=np.zeros(2),
                    heading_rad=heading,
                    inner_m=inner,
                    safety_m=safety,
                    preferred_code=code,
                )
            )
        ]
        assert best.loss == pytest.approx(min(losses), rel=1e-6, abs=1e-6)


def test_too_wide_a_formation_is_infeasible() -> None:
    box = [SQUARE * [50.0, 1.0] + [0.0, 6.0], SQUARE * [50.0, 1.0] + [0.0, -6.0]]
    region = largest_free_region(box, np.zeros(2), (-40.0, -20.0, 40.0, 20.0))
    line = ADJUSTER.place(
        "line",
        region,
        path_point_m=np.zeros(2),
        heading_rad=0.0,
        inner_m=5.0,
        safety_m=1.0,
        preferred_code=1.0,
    )
    column = ADJUSTER.place(
        "column",
        region,
        path_point_m=np.zeros(2),
        heading_rad=0.0,
        inner_m=5.0,
        safety_m=1.0,
        preferred_code=1.0,
    )
    assert line is None  # 20 m across a 10 m corridor
    assert column is not None and column.prototype == "column"


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 100_000))
def test_hungarian_assignment_is_optimal(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pos, slots = rng.uniform(-10, 10, (5, 2)), rng.uniform(-10, 10, (5, 2))
    perm = assign_slots(pos, slots)
    assert sorted(perm.tolist()) == list(range(5))
    cost = float(np.sum((pos - slots[perm]) ** 2))
    brute = min(
        float(np.sum((pos - slots[list(p)]) ** 2)) for p in itertools.permutations(range(5))
    )
    assert cost == pytest.approx(brute)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 100_000), st.floats(0.0, 1.0), st.sampled_from([None, *PROTOTYPE_CODES]))
def test_pruned_search_equals_solving_every_prototype(
    seed: int, code: float, current: str | None
) -> None:
    rng = np.random.default_rng(seed)
    obstacles = [
        c + SQUARE * rng.uniform(1.0, 5.0, 2)
        for c in rng.uniform(-40.0, 40.0, (30, 2))
        if np.linalg.norm(c) > 10.0
    ]
    region = largest_free_region(obstacles, np.zeros(2), (-40.0, -40.0, 40.0, 40.0))
    kwargs = dict(
        path_point_m=np.zeros(2),
        heading_rad=0.4,
        inner_m=float(rng.uniform(2, 9)),
        safety_m=1.5,
        preferred_code=code,
        current=current,
        switch_margin_m2=25.0,
    )
    pruned = ADJUSTER.best(region, **kwargs)  # type: ignore[arg-type]
    full = ADJUSTER.best(region, exhaustive=True, **kwargs)  # type: ignore[arg-type]
    assert (pruned is None) == (full is None)
    if pruned is not None and full is not None:
        assert pruned.prototype == full.prototype
        assert pruned.loss == pytest.approx(full.loss, rel=1e-6, abs=1e-6)


@settings(max_examples=25, deadline=None)
@given(
    st.integers(0, 100_000),
    st.integers(5, 120),
    st.floats(1.0, 12.0),
    st.floats(0.5, 8.0),
    st.floats(-np.pi, np.pi),
)
def test_compiled_solve_equals_a_plain_cvxpy_solve(
    seed: int, count: int, inner: float, safety: float, heading: float
) -> None:
    # about half of these programs are infeasible (wide formations in small regions)
    rng = np.random.default_rng(seed)
    obstacles = [
        c + SQUARE * rng.uniform(0.5, 4.0, 2)
        for c in rng.uniform(-50.0, 50.0, (count, 2))
        if np.linalg.norm(c) > 8.0
    ]
    region = largest_free_region(obstacles, np.zeros(2), (-50.0, -50.0, 50.0, 50.0))
    point = rng.uniform(-2.0, 2.0, 2)
    for name in PROTOTYPE_CODES:
        kwargs: dict[str, Any] = dict(
            path_point_m=point,
            heading_rad=heading,
            inner_m=inner,
            safety_m=safety,
            preferred_code=0.4,
        )
        fast = ADJUSTER.place(name, region, **kwargs)
        plain = ADJUSTER.place(name, region, reference=True, **kwargs)
        assert (fast is None) == (plain is None), name
        if fast is not None and plain is not None:
            assert fast.center_m == pytest.approx(plain.center_m, rel=1e-9, abs=1e-9)
            assert fast.scale_m == pytest.approx(plain.scale_m, rel=1e-9, abs=1e-9)
            assert fast.loss == pytest.approx(plain.loss, rel=1e-9, abs=1e-9)
            assert fast.slots_m == pytest.approx(plain.slots_m, rel=1e-9, abs=1e-9)


def test_compiled_program_with_a_parametrised_quadratic_and_infeasibility() -> None:
    # a parameter scales the quadratic term (P depends on parameters), another one is a
    # matrix; an infeasible instance reports cvxpy's status
    x = cvxpy.Variable(3)
    w = cvxpy.Parameter(nonneg=True)
    M = cvxpy.Parameter((4, 3))
    r = cvxpy.Parameter(4)
    q = cvxpy.Parameter(3)
    problem = cvxpy.Problem(
        cvxpy.Minimize(w * cvxpy.sum_squares(x) + q @ x + 1.5), [M @ x <= r, x[0] >= -5.0]
    )
    program = CompiledProgram(problem)
    rng = np.random.default_rng(3)
    for trial in range(12):
        values: dict[Any, Any] = {
            w: float(rng.uniform(0.1, 3.0)),
            M: rng.normal(size=(4, 3)),
            r: rng.uniform(-1.0, 2.0, 4),
            q: rng.normal(size=3),
        }
        if trial == 0:  # x0 ≤ −6 and x0 ≥ −5
            values[M] = np.zeros((4, 3))
            values[M][0, 0] = 1.0
            values[r] = np.array([-6.0, 1.0, 1.0, 1.0])
        status = program.solve(values)
        value, xs = program.value, program.variable(x)
        assert program.solve(values) == status  # again, from the cache of latest solves
        assert program.value == value or (math.isnan(value) and math.isnan(program.value))
        if status == cvxpy.OPTIMAL:
            np.testing.assert_array_equal(program.variable(x), xs)
        assert program.solve(values, reference=True) == status
        if trial == 0:
            assert status == cvxpy.INFEASIBLE
        if status == cvxpy.OPTIMAL:
            assert value == pytest.approx(program.value, rel=1e-9, abs=1e-9)
            assert xs == pytest.approx(program.variable(x), rel=1e-9, abs=1e-9)
            assert xs == pytest.approx(np.asarray(x.value), rel=1e-9, abs=1e-9)
    with pytest.raises(ValueError):
        program.solve({w: 1.0})
    with pytest.raises(ValueError):
        program.solve({w: 1.0, M: np.zeros((4, 4)), r: np.zeros(4), q: np.zeros(3)})
