"""The paper's evaluation (§IV, Fig. 5 and 6): ``python -m models.evaluate --out DIR``.

Simulated participants (:mod:`models.participants`) answer at places of an
environment pool (the feature generator of :mod:`models.environments`, or the
simulator's ``python -m sim.dataset`` file via ``--dataset``). For each
participant and unseen target scene, PLBA (:class:`~models.PreferenceGP`), ridge
and the MLP ensemble are trained on the other scenes and updated one answer at
a time in the target (Fig. 5A); trained on one scene and updated once in
another (Fig. 5B, with Spearman ρ against scene similarity); and traced for
narrow street → park and river → park (Fig. 6). Fig. 5C is a t-SNE of the
features, Fig. 5D the scene similarity matrix. Writes PNGs, ``metrics.json``
and ``report.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.stats import spearmanr
from tqdm import tqdm

from models import _figures as figures
from models.base import behaviour_bounds, behaviour_prior_sd
from models.environments import SCENES
from models.experiments import (
    EnvironmentPool,
    ModelFactory,
    Protocol,
    adaptation_curve,
    load_pool,
    mean_and_interval,
    population_sd,
    scene_similarity,
    synthetic_pool,
)
from models.gp import PreferenceGP
from models.linear import LinearPreference
from models.neural import NeuralPreference
from models.participants import Population

log = logging.getLogger(__name__)
Array = NDArray[np.float64]
METHODS = ("plba", "linear", "nn")
ABLATIONS = ("plba_no_link", "linear_link")
"""Fig. 5A only: PLBA without the logit link of the bounded behaviours, and ridge
with it, to show how much of PLBA's lead the link alone accounts for."""


@dataclass(frozen=True)
class Settings:
    """Sizes of one evaluation run (``--quick`` shrinks them)."""

    participants: int
    targets: tuple[str, ...]
    pair_participants: int
    pairs_per_source: int
    gp_iterations: int
    nn_iterations: int
    per_scene: int
    protocol: Protocol
    pair_train: int
    variant: str
    seed: int


def settings_for(quick: bool, variant: str, seed: int) -> Settings:
    if quick:
        return Settings(
            participants=3,
            targets=("narrow_street", "bridge", "park", "forest"),
            pair_participants=1,
            pairs_per_source=2,
            gp_iterations=100,
            nn_iterations=300,
            per_scene=50,
            protocol=Protocol(train_per_scene=20, test=30, updates=10),
            pair_train=30,
            variant=variant,
            seed=seed,
        )
    return Settings(
        participants=10,
        targets=SCENES,
        pair_participants=2,
        pairs_per_source=4,
        gp_iterations=300,
        nn_iterations=500,
        per_scene=80,
        protocol=Protocol(train_per_scene=20, test=40, updates=10),
        pair_train=30,
        variant=variant,
        seed=seed,
    )


def factories(s: Settings) -> dict[str, ModelFactory]:
    """One fresh model per call, for each method and ablation."""
    bounds = behaviour_bounds()
    return {
        "plba": lambda seed: PreferenceGP(
            seed=seed,
            iterations=s.gp_iterations,
            output_scale=behaviour_prior_sd(),
            output_bounds=bounds,
        ),
        "linear": lambda seed: LinearPreference(seed=seed),
        "nn": lambda seed: NeuralPreference(seed=seed, iterations=s.nn_iterations),
        "plba_no_link": lambda seed: PreferenceGP(
            seed=seed, iterations=s.gp_iterations, output_scale=behaviour_prior_sd()
        ),
        "linear_link": lambda seed: LinearPreference(seed=seed, output_bounds=bounds),
    }


def fig5a(
    pool: EnvironmentPool, pop: Population, s: Settings, sd: Array, bar: tqdm[Any]
) -> dict[str, Array]:
    """``(runs, updates + 1)`` loss curves per method and ablation (participant × target runs)."""
    make = factories(s)
    curves: dict[str, list[Array]] = {m: [] for m in METHODS + ABLATIONS}
    for pi in range(s.participants):
        for ti, target in enumerate(s.targets):
            sources = [x for x in pool.scenes if x != target]
            seed = s.seed + 1000 * pi + ti
            for m in METHODS + ABLATIONS:
                curve = adaptation_curve(
                    make[m], pop[pi], pool, sources, target, s.protocol, sd, seed
                )
                curves[m].append(curve)
                bar.update()
    return {m: np.stack(c) for m, c in curves.items()}


def fig5b(
    pool: EnvironmentPool, pop: Population, s: Settings, sd: Array, bar: tqdm[Any]
) -> tuple[list[tuple[str, str]], dict[str, Array]]:
    """Source → target pairs and, per method, the loss after one update (mean over people)."""
    make = factories(s)
    rng = np.random.default_rng(s.seed)
    pairs: list[tuple[str, str]] = []
    for source in pool.scenes:
        others = [t for t in pool.scenes if t != source]
        picks = rng.choice(len(others), size=min(s.pairs_per_source, len(others)), replace=False)
        pairs += [(source, others[i]) for i in sorted(picks)]
    proto = Protocol(train_per_scene=s.pair_train, test=s.protocol.test, updates=1)
    errors = {m: np.zeros(len(pairs)) for m in METHODS}
    for k, (source, target) in enumerate(pairs):
        for pi in range(s.pair_participants):
            seed = s.seed + 7919 * pi + k
            for m in METHODS:
                curve = adaptation_curve(make[m], pop[pi], pool, [source], target, proto, sd, seed)
                errors[m][k] += curve[1] / s.pair_participants
                bar.update()
    return pairs, errors


def fig6(
    pool: EnvironmentPool, pop: Population, s: Settings, sd: Array, bar: tqdm[Any]
) -> dict[str, dict[str, Array]]:
    """Mean loss curves for narrow street → park and river → park."""
    make = factories(s)
    proto = Protocol(train_per_scene=s.pair_train, test=s.protocol.test, updates=10)
    panels: dict[str, dict[str, Array]] = {}
    for source in ("narrow_street", "river"):
        if source not in pool.scenes or "park" not in pool.scenes:
            continue
        runs: dict[str, list[Array]] = {m: [] for m in METHODS}
        for pi in range(max(2, s.pair_participants)):
            for m in METHODS:
                runs[m].append(
                    adaptation_curve(make[m], pop[pi], pool, [source], "park", proto, sd, pi)
                )
                bar.update()
        panels[f"{source} → park"] = {m: np.mean(r, axis=0) for m, r in runs.items()}
    return panels


def _tsne(pool: EnvironmentPool, seed: int) -> tuple[Array, NDArray[np.str_]]:
    from sklearn.manifold import TSNE

    rng = np.random.default_rng(seed)
    idx = rng.choice(len(pool.X), size=min(800, len(pool.X)), replace=False)
    X = pool.X[idx]
    sd = X.std(0)
    xs = (X - X.mean(0)) / np.where(sd > 1e-12, sd, 1.0)
    emb = TSNE(n_components=2, perplexity=30, random_state=seed, init="pca").fit_transform(xs)
    return np.asarray(emb, dtype=np.float64), pool.scene[idx]


def evaluate(
    out: Path,
    *,
    quick: bool,
    dataset: Path | None,
    variant: str,
    seed: int,
    settings: Settings | None = None,
) -> dict[str, Any]:
    """Run everything, write the figures, ``metrics.json`` and ``report.md``; return the metrics.

    ``settings`` overrides the sizes chosen by ``quick`` (tests use tiny ones).
    """
    out.mkdir(parents=True, exist_ok=True)
    s = settings if settings is not None else settings_for(quick, variant, seed)
    started = time.perf_counter()
    pool = load_pool(dataset) if dataset is not None else synthetic_pool(s.per_scene, seed)
    s = replace(s, targets=tuple(t for t in s.targets if t in pool.scenes))
    pop = Population.sample(size=20, seed=seed, variant=variant)  # type: ignore[arg-type]
    sd = population_sd(pop, pool)
    n_pairs = len(pool.scenes) * min(s.pairs_per_source, len(pool.scenes) - 1)
    total = len(METHODS + ABLATIONS) * s.participants * len(s.targets) + len(METHODS) * (
        n_pairs * s.pair_participants + 2 * max(2, s.pair_participants)
    )
    with tqdm(total=total, desc="models.evaluate", file=sys.stderr) as bar:
        curves = fig5a(pool, pop, s, sd, bar)
        pairs, errors = fig5b(pool, pop, s, sd, bar)
        panels = fig6(pool, pop, s, sd, bar)
    sim = scene_similarity(pool)
    index = {name: i for i, name in enumerate(pool.scenes)}
    pair_sim = np.array([sim[index[a], index[b]] for a, b in pairs])
    rho = {m: float(spearmanr(pair_sim, errors[m]).statistic) for m in METHODS}
    summary = {m: mean_and_interval(curves[m]) for m in METHODS}
    ablation = {m: mean_and_interval(curves[m]) for m in ABLATIONS}
    figures.loss_curves(out / "fig5a_loss.png", summary)
    figures.similarity_scatter(out / "fig5b_similarity.png", pair_sim, errors, rho)
    emb, emb_scenes = _tsne(pool, seed)
    figures.tsne(out / "fig5c_tsne.png", emb, emb_scenes, pool.scenes)
    figures.similarity_matrix(out / "fig5d_similarity_matrix.png", sim, pool.scenes)
    if panels:
        figures.traces(out / "fig6_traces.png", panels)
    metrics = _metrics(s, pool, dataset, summary, rho, pairs, pair_sim, errors, panels, sim)
    metrics["ablation_loss_after_updates"] = {m: ablation[m][0].tolist() for m in ABLATIONS}
    metrics["elapsed_s"] = time.perf_counter() - started
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    from models._report import write_report

    write_report(out / "report.md", metrics)
    return metrics


def _metrics(
    s: Settings,
    pool: EnvironmentPool,
    dataset: Path | None,
    summary: dict[str, tuple[Array, Array, Array]],
    rho: dict[str, float],
    pairs: list[tuple[str, str]],
    pair_sim: Array,
    errors: dict[str, Array],
    panels: dict[str, dict[str, Array]],
    sim: Array,
) -> dict[str, Any]:
    loss = {m: summary[m][0].tolist() for m in METHODS}
    best_baseline_5 = min(loss["linear"][5], loss["nn"][5])
    return {
        "loss_after_updates": loss,
        "loss_ci95": {m: [summary[m][1].tolist(), summary[m][2].tolist()] for m in METHODS},
        "similarity_spearman": rho,
        "targets": {
            "plba_over_best_baseline_at_5": loss["plba"][5] / best_baseline_5,
            "plba_at_5_le_third_of_best_baseline": loss["plba"][5] <= best_baseline_5 / 3.0,
            "plba_spearman_negative": rho["plba"] < 0,
        },
        "pairs": [
            {
                "source": a,
                "target": b,
                "similarity": float(x),
                **{m: float(errors[m][k]) for m in METHODS},
            }
            for k, ((a, b), x) in enumerate(zip(pairs, pair_sim, strict=True))
        ],
        "fig6": {
            title: {m: c.tolist() for m, c in curves.items()} for title, curves in panels.items()
        },
        "scene_similarity": {"scenes": list(pool.scenes), "matrix": sim.tolist()},
        "settings": {**asdict(s), "protocol": asdict(s.protocol)},
        "features": {
            "source": str(dataset) if dataset else "models.environments generator",
            "names": list(pool.feature_names),
            "rows": int(pool.X.shape[0]),
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.evaluate", description=__doc__)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--quick", action="store_true", help="fewer runs (under 3 minutes)")
    parser.add_argument("--dataset", type=Path, default=None, help="sim.dataset .npz file")
    parser.add_argument("--variant", choices=("complex", "simple"), default="complex")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    # Hundreds of small fits: one thread each avoids thread contention on a
    # shared machine (this is the process entry point, not an import side effect).
    torch.set_num_threads(1)
    metrics = evaluate(
        args.out, quick=args.quick, dataset=args.dataset, variant=args.variant, seed=args.seed
    )
    loss = metrics["loss_after_updates"]
    for m in METHODS:
        print(
            f"{m:>7s} loss after 0/1/5/10 updates: "
            + " / ".join(f"{loss[m][k]:.4f}" for k in (0, 1, 5, 10))
        )
    print("spearman:", json.dumps(metrics["similarity_spearman"]))
    print(f"wrote {args.out / 'report.md'}, {args.out / 'metrics.json'} and figures")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
