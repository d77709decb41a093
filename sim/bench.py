"""Benchmark of the robot side: ``python -m sim.bench --json``.

Runs in one go and prints one JSON object on the last stdout line (progress on
stderr). Keys:

* ``rtf_5``, ``rtf_50``: simulated over wall time of the full mission loop
  (5 / 50 drones, decisions at 1 Hz, fixed preferences, no guidance);
* ``decision_ms_p50``, ``decision_ms_p95``: one decision point (features, IRIS,
  adjustment over all prototypes), from the 5-drone run;
* ``state_ms_p50``, ``state_bytes``: exporting and encoding the whole mission state
  after a decision (what the console saves at each one, :mod:`sim.mission_state`),
  5 drones, and its encoded size;
* ``iris_ms_p50_50``, ``iris_ms_p50_300``: :func:`sim.regions.largest_free_region`
  with 50 and 300 obstacles in a 100 m window;
* ``ref_iris_ms_p50_300``, ``iris_area_ratio``: the plain cvxpy IRIS on the same
  300-obstacle inputs, and the median ratio of region areas (ours / reference;
  ``iris_area_ratio_min`` the worst, ``iris_speedup_300_paired`` the time ratio
  measured on those same inputs);
* ``astar_ms``: A* across the whole site (2 m cells, corner to corner);
* ``collisions``, ``speed_violations``, ``min_inner_ratio``, ``min_clearance_ratio``:
  over 10 seeds × every scene type, preferences drawn across their ranges;
* ``mission_build_ms_cold``, ``mission_build_ms_cached``: constructing a 5-drone
  :class:`~sim.mission.Mission` with its site not yet built and with the site shared
  from :mod:`sim.site_cache` (median of 3); ``site_ms_cold``, ``site_ms_cached``: what a
  session's viewer asks the cache for, the same way. ``--site-cache`` prints only these.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from sim.behaviour import DEFAULT, RANGE_HIGH, RANGE_LOW, Behaviour
from sim.mission import Mission
from sim.occupancy import ObstacleSet
from sim.planning import astar
from sim.protocols import FixedPreference, NoGuidance
from sim.records import MissionConfig
from sim.regions import largest_free_region
from sim.regions_reference import reference_free_region
from sim.site import SCENE_TYPES, generate_site
from sim.site_cache import clear as clear_site_cache
from sim.site_cache import shared_site

log = logging.getLogger(__name__)


def random_window(rng: np.random.Generator, count: int) -> list[NDArray[np.float64]]:
    """``count`` random convex obstacles (boxes and octagons, 0.5–3 m) in a 100 m window
    around the origin, none within 4 m of it."""
    out: list[NDArray[np.float64]] = []
    ang = np.arange(8) * np.pi / 4
    octagon = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    while len(out) < count:
        c = rng.uniform(-50.0, 50.0, 2)
        if np.linalg.norm(c) < 4.0:
            continue
        if rng.random() < 0.5:
            out.append(c + square * rng.uniform(0.5, 3.0, 2))
        else:
            out.append(c + octagon * rng.uniform(0.3, 2.0))
    return out


def bench_iris(rng: np.random.Generator, *, trials: int, ref_trials: int) -> dict[str, float]:
    bounds = (-50.0, -50.0, 50.0, 50.0)
    seed = np.zeros(2)
    result: dict[str, float] = {}
    for count in (50, 300):
        times = []
        for _ in tqdm(range(trials), desc=f"iris {count}", file=sys.stderr, leave=False):
            obstacles = random_window(rng, count)
            t0 = time.perf_counter()
            largest_free_region(obstacles, seed, bounds)
            times.append(time.perf_counter() - t0)
        result[f"iris_ms_p50_{count}"] = 1e3 * float(np.median(times))
    ours, ref, ratios = [], [], []
    for _ in tqdm(range(ref_trials), desc="reference iris", file=sys.stderr, leave=False):
        obstacles = random_window(rng, 300)
        t0 = time.perf_counter()
        mine = largest_free_region(obstacles, seed, bounds)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        theirs = reference_free_region(obstacles, seed, bounds)
        ref.append(time.perf_counter() - t0)
        ratios.append(mine.area_m2() / theirs.area_m2())
    result["ref_iris_ms_p50_300"] = 1e3 * float(np.median(ref))
    result["iris_area_ratio"] = float(np.median(ratios))
    result["iris_area_ratio_min"] = float(np.min(ratios))
    result["iris_speedup_300_paired"] = float(np.median(ref) / np.median(ours))
    return result


def bench_astar() -> dict[str, float]:
    """A* across the whole site (2 m cells, band 15–30 m, inflated 5 m): corner to corner,
    edge to edge; median and worst of the six."""
    site = generate_site(0)
    grid = (
        ObstacleSet.from_site(site).grid(15.0, 30.0, bounds_m=site.bounds_m, cell_m=2.0)
    ).inflated(5.0)
    pairs = [
        ((3.0, 3.0), (397.0, 397.0)),
        ((3.0, 397.0), (397.0, 3.0)),
        ((3.0, 200.0), (397.0, 200.0)),
        ((200.0, 3.0), (200.0, 397.0)),
        ((50.0, 15.0), (350.0, 385.0)),
        ((397.0, 397.0), (3.0, 3.0)),
    ]
    times = []
    for a, b in pairs:
        t0 = time.perf_counter()
        astar(grid, np.array(a), np.array(b))
        times.append(time.perf_counter() - t0)
    return {"astar_ms": 1e3 * float(np.median(times)), "astar_ms_max": 1e3 * float(np.max(times))}


def bench_rtf(num_drones: int, duration_s: float) -> tuple[float, list[float]]:
    config = MissionConfig(seed=0, num_drones=num_drones, max_duration_s=duration_s)
    with Mission(config, FixedPreference(DEFAULT), NoGuidance()) as mission:
        t0 = time.perf_counter()
        mission.run()
        wall = time.perf_counter() - t0
        return mission.sim_time_s / wall, mission.decision_wall_ms


def bench_state(duration_s: float) -> dict[str, float]:
    """Time :meth:`Mission.export_state` plus :meth:`MissionState.to_bytes` after every
    decision of a 5-drone mission."""
    times: list[float] = []
    sizes: list[int] = []
    mission: Mission

    def export(_: object) -> None:
        t0 = time.perf_counter()
        sizes.append(len(mission.export_state().to_bytes()))
        times.append(time.perf_counter() - t0)

    config = MissionConfig(seed=0, num_drones=5, max_duration_s=duration_s)
    with Mission(config, FixedPreference(DEFAULT), NoGuidance(), on_decision=export) as m:
        mission = m
        m.run()
    return {"state_ms_p50": 1e3 * float(np.median(times)), "state_bytes": float(max(sizes))}


def bench_safety(*, seeds: int, duration_s: float) -> dict[str, float]:
    rng = np.random.default_rng(2026)
    totals = {"collisions": 0.0, "speed_violations": 0.0}
    inner, clear = math.inf, math.inf
    runs = [(seed, scene) for seed in range(seeds) for scene in SCENE_TYPES]
    for seed, scene in tqdm(runs, desc="safety", file=sys.stderr):
        behaviour = Behaviour.from_array(rng.uniform(RANGE_LOW, RANGE_HIGH))
        config = MissionConfig(seed=seed, scene_types=(scene,), max_duration_s=duration_s)
        with Mission(config, FixedPreference(behaviour), NoGuidance()) as mission:
            m = mission.run()
        totals["collisions"] += m.collisions
        totals["speed_violations"] += m.speed_violations
        inner = min(inner, m.min_inner_ratio)
        clear = min(clear, m.min_clearance_ratio)
        if m.collisions or m.speed_violations:
            log.warning("seed %d %s %s: %s", seed, scene, behaviour, m)
    return {**totals, "min_inner_ratio": inner, "min_clearance_ratio": clear}


def bench_site_cache(repeats: int = 3) -> dict[str, float]:
    """Build a mission (and a viewer's site) with the site cache cold and warm."""
    config = MissionConfig(seed=0, num_drones=5)

    def timed(build: Callable[[], object], *, cold: bool) -> float:
        times = []
        for _ in range(repeats):
            if cold:
                clear_site_cache()
            t0 = time.perf_counter()
            built = build()
            times.append(time.perf_counter() - t0)
            if isinstance(built, Mission):
                built.close()
        return 1e3 * float(np.median(times))

    def mission() -> Mission:
        return Mission(config, FixedPreference(DEFAULT), NoGuidance())

    def site() -> object:
        return shared_site(config.seed, scene_types=config.scene_types, size_m=config.size_m)

    out = {
        "mission_build_ms_cold": timed(mission, cold=True),
        "mission_build_ms_cached": timed(mission, cold=False),
        "site_ms_cold": timed(site, cold=True),
        "site_ms_cached": timed(site, cold=False),
    }
    clear_site_cache()
    return out


def run(*, quick: bool = False) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {}
    rtf5, decisions = bench_rtf(5, 60.0 if quick else 120.0)
    out["rtf_5"] = rtf5
    out["decision_ms_p50"] = float(np.percentile(decisions, 50))
    out["decision_ms_p95"] = float(np.percentile(decisions, 95))
    out.update(bench_state(30.0 if quick else 60.0))
    out["rtf_50"], _ = bench_rtf(50, 10.0 if quick else 30.0)
    out.update(bench_iris(rng, trials=10 if quick else 30, ref_trials=3 if quick else 10))
    out.update(bench_astar())
    out.update(bench_safety(seeds=2 if quick else 10, duration_s=20.0 if quick else 40.0))
    out.update(bench_site_cache())
    out["collisions"] = int(out["collisions"])
    out["speed_violations"] = int(out["speed_violations"])
    out["state_bytes"] = int(out["state_bytes"])
    return _rounded(out)


def _rounded(out: dict[str, Any]) -> dict[str, Any]:
    # JSON has no infinity: a ratio that never had a settled formation to measure is null
    return {
        k: (round(v, 4) if math.isfinite(v) else None) if isinstance(v, float) else v
        for k, v in out.items()
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench", description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--quick", action="store_true", help="fewer seeds and shorter runs")
    parser.add_argument("--out", type=Path, help="also write the JSON object to this file")
    parser.add_argument(
        "--site-cache", action="store_true", help="only the site cache's cold and cached builds"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    result = _rounded(bench_site_cache()) if args.site_cache else run(quick=args.quick)
    line = json.dumps(result, sort_keys=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(line + "\n")
        print(f"results written to {args.out} and to the last line of stdout", file=sys.stderr)
    else:
        print("results: the JSON object on the last line of stdout", file=sys.stderr)
    if args.json:
        print(line)
    else:
        for key, value in result.items():
            print(f"{key:>24}: {value}")
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
