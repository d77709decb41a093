"""The refit benchmark: how long the front's predictions wait while a learner refits.

``python -m app.services.bench --json`` teaches a ``plba`` learner (the console's GP
preset, no database) ``--rows`` population answers (its population GP is fitted at
:data:`~app.services.learner.LEARN_AFTER_ROWS`), then the
:data:`~app.services.learner.REFIT_EVERY` answers of one more session, whose end makes
its first full refit due (its refit interval is set so that no refit runs before: the
same history for every executor).
While the refit runs the main thread predicts for a session as a mission does at each
decision, back to back, and times every call; the same loop with no refit running is
the baseline. It does so for each executor asked (``--executor``): in process (the fit
in the learner's background thread, as the console did before Ray) and Ray (a local
Ray of ``--ray-cpus`` CPUs, started here; the fit runs in a worker).

Printed (one JSON object with ``--json``): ``load_1m`` (the machine's load average at
the start) and, under each executor's name, ``executor``, ``rows``,
``refit_s`` (the refit's wall seconds, from the session's end to the model installed),
``fit_s`` (the fit alone, where it ran), ``end_session_ms`` (how long the session's end
kept its caller), ``predictions`` (made during the refit), ``predict_ms_p50`` /
``predict_ms_p99`` / ``predict_ms_max`` during the refit and ``baseline_ms_p50`` /
``baseline_ms_p99`` without one, and ``installed`` (the refit replaced the model).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.services.learner import LEARN_AFTER_ROWS, REFIT_EVERY, StudyLearner
from app.services.refits import FitExecutor, FitJob, Fitted, PendingFit, RayFits, fit_in_process
from sim.behaviour import RANGE_HIGH, RANGE_LOW, Behaviour
from sim.descriptors import DESCRIPTOR_NAMES

BASELINE_S = 2.0
"""Seconds of predictions timed with no refit running."""


def _rows(n: int, seed: int) -> tuple[np.ndarray, list[Behaviour]]:
    """``n`` standardised places and a smooth preference over them (every behaviour
    rises with one descriptor)."""
    rng = np.random.default_rng(seed)
    X = 0.5 * rng.standard_normal((n, len(DESCRIPTOR_NAMES)))
    middle, span = (RANGE_LOW + RANGE_HIGH) / 2, RANGE_HIGH - RANGE_LOW
    Y = middle + 0.3 * span * np.tanh(X[:, :5])
    return X, [Behaviour.from_array(y) for y in Y]


def _percentile_ms(seconds: list[float], q: float) -> float:
    return round(1000.0 * float(np.percentile(seconds, q)), 3) if seconds else float("nan")


def _predict_for(learner: StudyLearner, x: np.ndarray, until: threading.Event) -> list[float]:
    times: list[float] = []
    while not until.is_set():
        start = time.perf_counter()
        learner.predict("watching", x)
        times.append(time.perf_counter() - start)
    return times


@dataclass
class _Timed:
    """An executor that keeps the fit seconds of each refit it ran."""

    inner: FitExecutor
    fit_s: list[float] = field(default_factory=list)

    def __call__(self, job: FitJob) -> PendingFit:
        return _TimedFit(self.inner(job), self.fit_s)


@dataclass
class _TimedFit:
    pending: PendingFit
    fit_s: list[float]

    def done(self) -> bool:
        return self.pending.done()

    def result(self) -> Fitted:
        fitted = self.pending.result()
        self.fit_s.append(fitted.fit_s)
        return fitted


def measure(executor: FitExecutor, name: str, rows: int, seed: int = 0) -> dict[str, Any]:
    """One executor's run (see the module docstring)."""
    timed = _Timed(executor)
    every = rows + REFIT_EVERY - LEARN_AFTER_ROWS  # the measured refit is the first
    learner = StudyLearner(None, "bench", "plba", refit_every=every, seed=seed, fit_executor=timed)
    X, Y = _rows(rows + REFIT_EVERY, seed)
    for i in range(rows):
        learner.learn(f"s{i // 2}", X[i], Y[i])
        if i % 2 or i == rows - 1:
            learner.end_session(f"s{i // 2}")
    learner.wait()  # the first fit (in the front, at LEARN_AFTER_ROWS) and its updates
    model = learner._model
    assert model is not None
    before = model.learned
    probe = X[0] + 0.1
    stop = threading.Event()
    timer = threading.Timer(BASELINE_S, stop.set)
    timer.start()
    baseline = _predict_for(learner, probe, stop)
    last = f"s{rows}"
    for i in range(rows, rows + REFIT_EVERY):
        learner.learn(last, X[i], Y[i])
    done = threading.Event()
    start = time.perf_counter()
    learner.end_session(last)
    ended = time.perf_counter() - start

    def finish() -> None:
        learner.wait()
        done.set()

    threading.Thread(target=finish, daemon=True).start()
    during = _predict_for(learner, probe, done)
    refit_s = time.perf_counter() - start
    installed = model.learned is not before
    return {
        "executor": name,
        "rows": rows,
        "refit_s": round(refit_s, 3),
        "fit_s": round(timed.fit_s[-1], 3) if timed.fit_s else None,
        "end_session_ms": round(1000.0 * ended, 3),
        "predictions": len(during),
        "predict_ms_p50": _percentile_ms(during, 50),
        "predict_ms_p99": _percentile_ms(during, 99),
        "predict_ms_max": round(1000.0 * max(during), 3) if during else float("nan"),
        "baseline_ms_p50": _percentile_ms(baseline, 50),
        "baseline_ms_p99": _percentile_ms(baseline, 99),
        "installed": installed,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.services.bench", description=__doc__)
    parser.add_argument("--executor", choices=("inprocess", "ray", "both"), default="both")
    parser.add_argument("--rows", type=int, default=80, help="population answers before")
    parser.add_argument("--ray-cpus", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.rows < LEARN_AFTER_ROWS:
        parser.error(f"--rows must be at least {LEARN_AFTER_ROWS} (the population GP's first fit)")
    import torch

    torch.set_num_threads(1)  # as the console runs (PLBA_TORCH_THREADS)
    results = []
    load = os.getloadavg()[0]
    if args.executor in ("inprocess", "both"):
        print("refit in process …", file=sys.stderr)
        results.append(measure(fit_in_process, "inprocess", args.rows))
    if args.executor in ("ray", "both"):
        import ray

        print(f"refit as a Ray task (a local Ray of {args.ray_cpus} CPUs) …", file=sys.stderr)
        ray.init(address="local", num_cpus=args.ray_cpus, include_dashboard=False)
        try:
            results.append(measure(RayFits(), "ray", args.rows))
        finally:
            ray.shutdown()
    out = {"load_1m": round(load, 2), **{r["executor"]: r for r in results}}
    print(json.dumps(out, sort_keys=True) if args.json else out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
