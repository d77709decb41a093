"""Benchmark of the preference model: ``python -m models.research.bench --json``.

One synthetic heteroscedastic problem (N = 1764, D = 16, d = 5, L = 3,
M = 64), the project's :class:`~models.PreferenceGP` against a reference built
from stock GPyTorch (:mod:`models.research.reference`), plus the two baselines, and
the one-point prediction of a PreferenceGP in the console's configuration (the
defaults with a logit link, 300 rows, 20 updates: ``console_predict_one_us_p50``),
and the live study's prediction for one participant through the console's own
model, :func:`models.presets.console_hierarchy` (:func:`live_model`: the
evaluation's place pool and simulated participants; 300 population answers, so
the learned population GP flies, plus a person with 12 answers:
``hierarchical_predict_one_us_p50``; its fixed-hyperparameter stage with 39
population answers: ``hierarchical_fixed_predict_one_us_p50``; each beside the
same prediction computed the straightforward ``(n, D)`` way in the same run,
``hierarchical_general_predict_one_us_p50`` and
``hierarchical_fixed_general_predict_one_us_p50``, and their ratios
``hierarchical_speedup`` and ``hierarchical_fixed_speedup``).
Progress goes to stderr; the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from tqdm import tqdm

from models.base import behaviour_bounds, behaviour_prior_sd
from models.environments import SCENES
from models.gp import PreferenceGP
from models.hierarchy import HierarchicalPreference
from models.linear import LinearPreference
from models.participants import Population
from models.presets import LEARN_AFTER_ROWS, console_hierarchy, input_weights
from models.research.experiments import synthetic_pool
from models.research.neural import NeuralPreference
from models.research.reference import (
    PlainHeteroscedasticLikelihood,
    ReferenceLMC,
    predict_reference,
    train_reference,
)

Array = NDArray[np.float64]
PERSON = "participant"
"""The participant whose one-point prediction is timed."""
ANSWERS_PER_PERSON = 12
"""Answers of each simulated participant (the timed one's and every earlier one's)."""


def make_problem(n: int, *, seed: int, num_features: int = 16) -> tuple[Array, Array, Array, Array]:
    """``X (n, D)``, noisy ``Y (n, 5)``, noiseless ``F (n, 5)``, true log noise ``(n, 5)``.

    Three smooth latent functions mixed into five outputs; log noise linear in
    two features, with a different slope per output (synthetic, fixed by seed 0).
    """
    shape_rng = np.random.default_rng(0)
    mixing = shape_rng.normal(size=(5, 3))
    slopes = shape_rng.normal(scale=0.8, size=(5, 2))
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.5, 1.5, size=(n, num_features))
    g = np.stack(
        [
            np.sin(2.0 * X[:, 0]) + 0.5 * X[:, 1],
            np.cos(1.5 * X[:, 2] + X[:, 3]),
            np.tanh(X[:, 4] * X[:, 5]) + 0.3 * X[:, 6] ** 2,
        ],
        axis=1,
    )
    F = g @ mixing.T
    log_noise = -2.5 + X[:, [0, 7]] @ slopes.T
    Y = F + rng.standard_normal(F.shape) * np.exp(0.5 * log_noise)
    return X, Y, F, log_noise


def _rmse(pred: Array, truth: Array) -> float:
    return float(np.sqrt(np.mean((pred - truth) ** 2)))


def _nlpd(mean: Array, var_y: Array, y: Array) -> float:
    return float(np.mean(0.5 * np.log(2 * np.pi * var_y) + (y - mean) ** 2 / (2 * var_y)))


def _p50_us(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e6)


def live_model(
    population_rows: int, *, seed: int = 0, per_scene: int = 50
) -> tuple[HierarchicalPreference, Array]:
    """The console's model as a live study flies it, and one place ``(1, D)`` to predict.

    :func:`models.presets.console_hierarchy` with :func:`~models.presets.input_weights`
    over the evaluation's inputs (:func:`models.research.experiments.synthetic_pool`'s place
    features, their scene-typical values and the scene indicators, standardised
    pool-wide; the features seen as deviations from their typical values), the
    behaviours' ranges and the middle of each as the prior. Earlier participants
    (:class:`models.participants.Population`) teach the population
    ``population_rows`` answers, :data:`ANSWERS_PER_PERSON` each at random places
    and all at once, as the end of their session does (the learned population GP is
    fitted once ``LEARN_AFTER_ROWS`` exist and updated after that); then
    :data:`PERSON` gives :data:`ANSWERS_PER_PERSON` answers of their own.
    """
    pool = synthetic_pool(per_scene, seed)
    X = pool.scene_inputs()
    num_inputs = X.shape[1]
    places = num_inputs - len(SCENES)  # the features, then their typical values
    bounds = behaviour_bounds()
    model = console_hierarchy(
        bounds=bounds,
        prior_mean=bounds.mean(axis=1),
        weights=input_weights(num_inputs, slice(places, num_inputs)),
        output_scale=behaviour_prior_sd(bounds),
        seed=seed,
        scene_columns=range(places, num_inputs),
        typical_of=[(j, places // 2 + j) for j in range(places // 2)],
    )
    rng = np.random.default_rng(seed)
    people = Population.sample(size=population_rows // ANSWERS_PER_PERSON + 2, seed=seed)
    for start, earlier in zip(range(0, population_rows, ANSWERS_PER_PERSON), people, strict=False):
        rows = rng.choice(len(X), min(ANSWERS_PER_PERSON, population_rows - start), replace=False)
        model.add_population(X[rows], earlier.answer_at(pool.z[rows], rng))
    rows = rng.permutation(len(X))[: ANSWERS_PER_PERSON + 1]
    person = people[-1]
    for row in rows[:-1]:
        model.add_answer(PERSON, X[row], person.answer_at(pool.z[row], rng)[0])
    return model, X[rows[-1:]]


def run(
    *, iterations: int = 300, repeats: int = 300, train_repeats: int = 2, seed: int = 0
) -> dict[str, Any]:
    """All benchmark numbers as a dict (times in s, ms or µs as the keys say).

    Training times are the minimum over ``train_repeats`` fresh fits (the
    machine is shared, so the minimum is the least disturbed measurement).
    """
    X, Y, _, _ = make_problem(1764, seed=seed)
    X_test, Y_test, F_test, log_noise_test = make_problem(1000, seed=seed + 1)
    out: dict[str, Any] = {"n": 1764, "D": 16, "d": 5, "L": 3, "M": 64, "iterations": iterations}
    out["kernel"] = "se"  # the reference is SE-only; the linear-kernel option is left out
    steps = tqdm(total=8, desc="models.research.bench", file=sys.stderr)
    # The first torch.optim.Adam in a process pays a one-off import (~1-3 s
    # here); pay it before either model is timed.
    torch.optim.Adam([torch.zeros(1, requires_grad=True)])

    train_times = []
    for _ in range(train_repeats):
        model = PreferenceGP(
            num_latents=3, num_inducing=64, iterations=iterations, seed=seed, linear_kernel=False
        )
        start = time.perf_counter()
        model.fit(X, Y)
        train_times.append(time.perf_counter() - start)
    out["train_s"] = min(train_times)
    pred = model.predict(X_test)
    out["rmse"] = _rmse(pred.mean, F_test)
    out["nlpd"] = _nlpd(pred.mean, pred.var_y, Y_test)
    learned = np.log(pred.var_y - pred.var_f)
    corr = [np.corrcoef(learned[:, i], log_noise_test[:, i])[0, 1] for i in range(5)]
    out["noise_log_corr"] = float(np.mean(corr))
    one = X_test[:1]
    out["predict_one_us_p50"] = _p50_us(lambda: model.predict(one), repeats)
    out["predict_1000_ms"] = _p50_us(lambda: model.predict(X_test), 20) / 1e3
    steps.update()

    update_ms = []
    for i in range(20):
        start = time.perf_counter()
        model.update(X_test[i : i + 1], Y_test[i : i + 1])
        update_ms.append((time.perf_counter() - start) * 1e3)
    out["update_ms_p50"] = float(np.median(update_ms))
    # updates may add inducing points (grow_inducing): the hot path after them
    out["inducing_after_updates"] = model.num_inducing
    out["predict_one_us_p50_after_updates"] = _p50_us(lambda: model.predict(one), repeats)
    steps.update()

    homo = PreferenceGP(
        num_latents=3,
        num_inducing=64,
        iterations=iterations,
        seed=seed,
        heteroscedastic=False,
        linear_kernel=False,
    )
    homo.fit(X, Y)
    hp = homo.predict(X_test)
    out["homo_nlpd"] = _nlpd(hp.mean, hp.var_y, Y_test)
    out["homo_rmse"] = _rmse(hp.mean, F_test)
    steps.update()

    ref_runs = [
        _reference(X, Y, X_test, F_test, iterations=iterations, repeats=repeats, seed=seed)
        for _ in range(train_repeats)
    ]
    out.update(ref_runs[-1])
    out["ref_train_s"] = min(r["ref_train_s"] for r in ref_runs)
    steps.update(2)

    # The console's model: the defaults (L = d, up to 128 inducing points, linear
    # kernel) with a logit link, on a study-sized data set; only its hot path is timed.
    span = Y.max(0) - Y.min(0)
    console = PreferenceGP(
        iterations=100, seed=seed, output_bounds=np.c_[Y.min(0) - span, Y.max(0) + span]
    )
    console.fit(X[:300], Y[:300])
    for i in range(20):
        console.update(X_test[i : i + 1], Y_test[i : i + 1])
    out["console_inducing"] = console.num_inducing
    out["console_predict_one_us_p50"] = _p50_us(lambda: console.predict(one), repeats)
    for key, rows in (
        ("hierarchical_predict_one_us_p50", 300),
        ("hierarchical_fixed_predict_one_us_p50", LEARN_AFTER_ROWS - 1),
    ):
        live, one_place = live_model(rows, seed=seed)
        if live.learns_hyperparameters:
            out["hierarchical_inducing"] = getattr(live.learned, "num_inducing", None)
        out[key] = _p50_us(partial(live.predict, one_place, PERSON), repeats)
        # the same prediction computed the straightforward (n, D) way, timed in this run
        general = partial(live._predict_general, live._inputs(one_place), PERSON)
        out[key.replace("_predict_", "_general_predict_")] = _p50_us(general, repeats)
    out["hierarchical_speedup"] = (
        out["hierarchical_general_predict_one_us_p50"] / out["hierarchical_predict_one_us_p50"]
    )
    out["hierarchical_fixed_speedup"] = (
        out["hierarchical_fixed_general_predict_one_us_p50"]
        / out["hierarchical_fixed_predict_one_us_p50"]
    )
    steps.update()

    linear = LinearPreference()
    linear.fit(X, Y)
    out["linear_rmse"] = _rmse(linear.predict(X_test).mean, F_test)
    nn = NeuralPreference(seed=seed)
    nn.fit(X, Y)
    out["nn_rmse"] = _rmse(nn.predict(X_test).mean, F_test)
    steps.update(2)
    steps.close()
    out["torch_threads"] = torch.get_num_threads()
    out["predict_speedup"] = out["ref_predict_one_us_p50"] / out["predict_one_us_p50"]
    out["train_ratio"] = out["train_s"] / out["ref_train_s"]
    return out


def _reference(
    X: Array, Y: Array, X_test: Array, F_test: Array, *, iterations: int, repeats: int, seed: int
) -> dict[str, float]:
    """Train and time the stock-GPyTorch reference on the same data (float32, as stock)."""
    x_mean, x_sd = X.mean(0), X.std(0)
    y_mean, y_sd = Y.mean(0), Y.std(0)
    x = torch.from_numpy((X - x_mean) / x_sd).float()
    y = torch.from_numpy((Y - y_mean) / y_sd).float()
    gen = torch.Generator().manual_seed(seed)
    inducing = torch.stack([x[torch.randperm(x.shape[0], generator=gen)[:64]] for _ in range(3)])
    ref = ReferenceLMC(inducing.clone(), num_tasks=5)
    lik = PlainHeteroscedasticLikelihood(5, x.shape[1])
    start = time.perf_counter()
    train_reference(ref, lik, x, y, iterations=iterations)
    train_s = time.perf_counter() - start
    xt = torch.from_numpy((X_test - x_mean) / x_sd).float()
    mean, _, _ = predict_reference(ref, lik, xt)
    rmse = _rmse(mean.double().numpy() * y_sd + y_mean, F_test)
    one = xt[:1]
    return {
        "ref_train_s": train_s,
        "ref_rmse": rmse,
        "ref_predict_one_us_p50": _p50_us(lambda: predict_reference(ref, lik, one), repeats),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.research.bench", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=300, help="timed predictions")
    parser.add_argument("--train-repeats", type=int, default=2, help="timed fits (min is kept)")
    args = parser.parse_args(argv)
    result = run(iterations=args.iterations, repeats=args.repeats, train_repeats=args.train_repeats)
    if not args.json:
        for key, value in result.items():
            print(f"{key:>24s}: {value}")
    print(json.dumps(result, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
