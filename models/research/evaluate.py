"""The paper's evaluation (§IV, Fig. 5 and 6), made honest.

``python -m models.research.evaluate --out DIR``.

Simulated participants (:mod:`models.participants`) answer at places of an
environment pool (the feature generator of :mod:`models.environments`, or the
simulator's ``python -m sim.dataset`` file via ``--dataset``). For each
participant and unseen target scene every method is trained on the other
scenes and updated one answer at a time in the target (Fig. 5A). The methods:
PLBA (the console's model, :class:`~models.presets.HierarchicalPLBA`: a
population GP plus a participant effect, with the scene identity among its
inputs; the paper's PLBA, :class:`~models.PreferenceGP` on the features alone,
is an ablation), the naive baselines of :mod:`models.research.naive`
(the scene mean of the first k answers; the population prior, the mean of the
other scenes' answers), ridge with PLBA's logit link, ridge, and the MLP
ensemble. Every tuned method gets the same hyperparameter search
(:mod:`models.research.search`: the same number of configurations, scored on the same
validation split of the source scenes by participants who are not evaluated,
never on the target). Fig. 5A runs in two worlds: the well-specified ``logit``
one and a ``misspecified`` one (:mod:`models.participants`). Then, in the logit
world and at default hyperparameters as in the paper: trained on one scene and
updated once in another (Fig. 5B, with Spearman ρ against scene similarity);
traced for narrow street → park and river → park (Fig. 6). Fig. 5C is a t-SNE
of the features, Fig. 5D the scene similarity matrix. Writes PNGs,
``metrics.json`` and ``report.md`` into ``--out``; ``--simulator-dataset FILE``
adds the Fig. 5A tables on a ``sim.dataset`` file (:func:`simulator_descriptors`).
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.stats import spearmanr
from tqdm import tqdm

from models.environments import SCENES
from models.participants import WORLDS, MisspecifiedParticipant, Participant, Population
from models.research import figures
from models.research.experiments import (
    EnvironmentPool,
    Protocol,
    adaptation_curve,
    load_pool,
    mean_and_interval,
    population_sd,
    scene_similarity,
    select,
    synthetic_pool,
    validation_score,
    validation_split,
)
from models.research.search import Spec, defaults, describe, grids

log = logging.getLogger(__name__)
Array = NDArray[np.float64]
METHODS = ("plba", "scene_mean", "population_prior", "linear_link", "linear", "nn")
"""Fig. 5A, both worlds: PLBA and every baseline."""
BASELINES = METHODS[1:]
PAPER_METHODS = ("plba", "linear", "nn")
"""Fig. 5B (the paper's three methods, default hyperparameters)."""
TRACE_METHODS = ("plba", "scene_mean", "linear_link", "linear", "nn")
"""Fig. 6 (default hyperparameters)."""
ABLATIONS = ("plba_gp", "plba_no_link")
"""Fig. 5A at PLBA's chosen hyperparameters: PLBA's population GP alone on the
features (no scene identity, no participant effect; the paper's PLBA), in both
worlds, and, in the logit world, that GP without the logit link of the bounded
behaviours: how much of PLBA's result the hierarchy and the link account for
(ridge with the link is a reported method)."""
WORLD_ABLATIONS = {"logit": ABLATIONS, "misspecified": ABLATIONS[:1]}
POPULATION_SIZE = 20


@dataclass(frozen=True)
class Settings:
    """Sizes of one evaluation run (``--quick`` shrinks them).

    ``validation_runs``: pseudo-target runs per target scene for the search (each
    by its own validation participant, ``participants``, ``participants + 1``, …);
    ``search``: run the search (False: every method at its defaults);
    ``worlds``: which of :data:`models.participants.WORLDS` Fig. 5A runs in.
    """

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
    validation_runs: int = 2
    search: bool = True
    worlds: tuple[str, ...] = WORLDS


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


# ------------------------------------------------------------------ running
@dataclass(frozen=True)
class Task:
    """One adaptation curve to compute (picklable, for worker processes)."""

    spec: Spec
    participant: Participant
    pool: EnvironmentPool
    sources: tuple[str, ...]
    target: str
    protocol: Protocol
    sd: Array
    seed: int


def _curve(task: Task) -> Array:
    return adaptation_curve(
        task.spec,
        task.participant,
        task.pool,
        task.sources,
        task.target,
        task.protocol,
        task.sd,
        task.seed,
    )


def _init_worker() -> None:
    torch.set_num_threads(1)
    logging.basicConfig(level=logging.WARNING)


@dataclass
class Runner:
    """Computes tasks in order, serially or in worker processes, ticking a progress bar."""

    bar: tqdm[Any]
    executor: Executor | None = None

    def __call__(self, tasks: Sequence[Task]) -> list[Array]:
        self.bar.total = (self.bar.total or 0) + len(tasks)
        self.bar.refresh()
        if self.executor is None:
            out = []
            for task in tasks:
                out.append(_curve(task))
                self.bar.update()
            return out
        futures = [self.executor.submit(_curve, task) for task in tasks]
        for _ in as_completed(futures):
            self.bar.update()
        return [f.result() for f in futures]


@contextmanager
def runner(jobs: int) -> Iterator[Runner]:
    """A :class:`Runner` with ``jobs`` worker processes (1: in this process).

    In this process torch runs on one thread while the runner is open (restored
    after): the fits are small, and several threads each on a loaded machine
    spin more than they compute.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with tqdm(total=0, desc="models.research.evaluate", file=sys.stderr) as bar:
            if jobs <= 1:
                yield Runner(bar)
                return
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker) as ex:
                yield Runner(bar, ex)
    finally:
        torch.set_num_threads(threads)


# ------------------------------------------------------------------ Fig. 5A
@dataclass
class WorldResult:
    """Fig. 5A in one world.

    ``curves[m]`` is ``(runs, updates + 1)``; row ``r`` is participant
    ``runs_index[r][0]`` in target ``runs_index[r][1]``. ``chosen[target][m]`` is
    the configuration label used, ``validation[target][m]`` the mean validation
    score of each configuration tried.
    """

    world: str
    curves: dict[str, Array]
    runs_index: list[tuple[int, str]]
    chosen: dict[str, dict[str, str]]
    validation: dict[str, dict[str, list[float]]]
    dissenters: list[int] = field(default_factory=list)


def _population(s: Settings, world: str) -> Population:
    size = max(POPULATION_SIZE, s.participants + s.validation_runs)
    return Population.sample(size=size, seed=s.seed, variant=s.variant, world=world)  # type: ignore[arg-type]


def fig5a(
    pool: EnvironmentPool,
    pop: Population,
    s: Settings,
    sd: Array,
    run: Runner,
    *,
    world: str,
    ablations: tuple[str, ...],
) -> WorldResult:
    """Search per target on the validation split, then every method's loss curves."""
    base = defaults(s.gp_iterations, s.nn_iterations)
    grid = grids(s.gp_iterations, s.nn_iterations) if s.search else {m: (base[m],) for m in METHODS}
    val_people = list(range(s.participants, s.participants + s.validation_runs))
    splits = {}
    val_tasks: list[tuple[str, str, int, Task]] = []
    for ti, target in enumerate(s.targets):
        sources = tuple(x for x in pool.scenes if x != target)
        splits[target] = validation_split(sources, val_people, s.validation_runs, s.seed + 31 * ti)
        for m in METHODS:
            if len(grid[m]) < 2:
                continue
            for ci, spec in enumerate(grid[m]):
                for v in splits[target]:
                    task = Task(
                        spec, pop[v.participant], pool, v.sources, v.scene, s.protocol, sd, v.seed
                    )
                    val_tasks.append((target, m, ci, task))
    val_curves = run([t for *_, t in val_tasks])
    scores: dict[str, dict[str, list[list[float]]]] = {
        t: {m: [[] for _ in grid[m]] for m in METHODS} for t in s.targets
    }
    for (target, m, ci, _), curve in zip(val_tasks, val_curves, strict=True):
        scores[target][m][ci].append(validation_score(curve))
    chosen_spec: dict[str, dict[str, Spec]] = {}
    for target in s.targets:
        chosen_spec[target] = {
            m: grid[m][select(scores[target][m])] if len(grid[m]) > 1 else grid[m][0]
            for m in METHODS
        }
        for name in ablations:
            chosen_spec[target][name] = chosen_spec[target]["plba"].with_kind(name)
    names = METHODS + ablations
    tasks: list[tuple[str, Task]] = []
    runs_index: list[tuple[int, str]] = []
    for pi in range(s.participants):
        for ti, target in enumerate(s.targets):
            sources = tuple(x for x in pool.scenes if x != target)
            seed = s.seed + 1000 * pi + ti
            runs_index.append((pi, target))
            for m in names:
                spec = chosen_spec[target][m]
                tasks.append((m, Task(spec, pop[pi], pool, sources, target, s.protocol, sd, seed)))
    out = run([t for _, t in tasks])
    curves: dict[str, list[Array]] = {m: [] for m in names}
    for (m, _), curve in zip(tasks, out, strict=True):
        curves[m].append(curve)
    return WorldResult(
        world=world,
        curves={m: np.stack(c) for m, c in curves.items()},
        runs_index=runs_index,
        chosen={t: {m: spec.label() for m, spec in c.items()} for t, c in chosen_spec.items()},
        validation={
            t: {m: [float(np.mean(x)) for x in scores[t][m]] for m in METHODS if len(grid[m]) > 1}
            for t in s.targets
        },
        dissenters=[
            p.pid
            for p in pop.participants[: s.participants]
            if isinstance(p, MisspecifiedParticipant) and p.dissenter
        ],
    )


def _worlds(
    pool: EnvironmentPool, s: Settings, run: Runner
) -> tuple[dict[str, WorldResult], dict[str, Array]]:
    results: dict[str, WorldResult] = {}
    sds: dict[str, Array] = {}
    for world in s.worlds:
        pop = _population(s, world)
        sds[world] = population_sd(pop, pool)
        results[world] = fig5a(
            pool, pop, s, sds[world], run, world=world, ablations=WORLD_ABLATIONS.get(world, ())
        )
    return results, sds


def _world_metrics(r: WorldResult, s: Settings) -> dict[str, Any]:
    """Loss tables, where PLBA wins and loses against the scene mean, and the search."""
    names = list(r.curves)
    summary = {m: mean_and_interval(r.curves[m]) for m in names}
    k = min(5, s.protocol.updates)
    diff = r.curves["plba"][:, k] - r.curves["scene_mean"][:, k]
    d_mean, d_lo, d_hi = mean_and_interval(diff[:, None])
    by_target = {
        t: {
            m: float(
                np.mean([r.curves[m][i, k] for i, (_, tt) in enumerate(r.runs_index) if tt == t])
            )
            for m in METHODS
        }
        for t in s.targets
    }
    out: dict[str, Any] = {
        "loss_after_updates": {m: summary[m][0].tolist() for m in METHODS},
        "loss_ci95": {m: [summary[m][1].tolist(), summary[m][2].tolist()] for m in METHODS},
        "ablation_loss_after_updates": {m: summary[m][0].tolist() for m in ABLATIONS if m in names},
        "plba_minus_scene_mean_at_5": {
            "mean": float(d_mean[0]),
            "ci95": [float(d_lo[0]), float(d_hi[0])],
            "runs_plba_better": int(np.sum(diff < 0)),
            "runs": int(diff.size),
        },
        "loss_at_5_by_target": by_target,
        "hyperparameters": {"chosen": r.chosen, "validation_loss": r.validation},
    }
    if r.dissenters:
        groups = {
            "dissenters": [i for i, (p, _) in enumerate(r.runs_index) if p in r.dissenters],
            "others": [i for i, (p, _) in enumerate(r.runs_index) if p not in r.dissenters],
        }
        out["dissenters"] = r.dissenters
        out["loss_at_5_by_group"] = {
            g: {m: float(np.mean(r.curves[m][idx, k])) for m in METHODS}
            for g, idx in groups.items()
            if idx
        }
    return out


def simulator_descriptors(
    dataset: Path, *, settings: Settings, run: Runner | None = None, jobs: int = 1
) -> dict[str, Any]:
    """The report's "Simulator descriptors" section: Fig. 5A on a ``sim.dataset`` file.

    The hook for the simulator's place descriptors: loads ``dataset`` (the
    ``python -m sim.dataset`` ``.npz``: ``X``, ``scene``, ``feature_names``) and runs
    Fig. 5A in every world of ``settings`` with every method and the same search
    as the main run. Returns ``{"source", "features", "rows", "worlds": {world:
    {"loss_after_updates", "loss_ci95", "plba_over_scene_mean_at_5", ...}}}``.
    """
    if run is None:
        with runner(jobs) as own:
            return simulator_descriptors(dataset, settings=settings, run=own)
    pool = load_pool(dataset)
    s = replace(settings, targets=tuple(t for t in settings.targets if t in pool.scenes))
    results, _ = _worlds(pool, s, run)
    worlds = {}
    for world, r in results.items():
        m = _world_metrics(r, s)
        loss = m["loss_after_updates"]
        k = min(5, s.protocol.updates)
        m["plba_over_scene_mean_at_5"] = loss["plba"][k] / loss["scene_mean"][k]
        worlds[world] = m
    return {
        "source": str(dataset),
        "features": list(pool.feature_names),
        "rows": int(pool.X.shape[0]),
        "targets": list(s.targets),
        "worlds": worlds,
    }


# ------------------------------------------------------------ Fig. 5B and 6
def fig5b(
    pool: EnvironmentPool, pop: Population, s: Settings, sd: Array, run: Runner
) -> tuple[list[tuple[str, str]], dict[str, Array]]:
    """Source → target pairs and, per method, the loss after one update (mean over people)."""
    make = defaults(s.gp_iterations, s.nn_iterations)
    rng = np.random.default_rng(s.seed)
    pairs: list[tuple[str, str]] = []
    for source in pool.scenes:
        others = [t for t in pool.scenes if t != source]
        picks = rng.choice(len(others), size=min(s.pairs_per_source, len(others)), replace=False)
        pairs += [(source, others[i]) for i in sorted(picks)]
    proto = Protocol(train_per_scene=s.pair_train, test=s.protocol.test, updates=1)
    tasks: list[tuple[int, str, Task]] = []
    for k, (source, target) in enumerate(pairs):
        for pi in range(s.pair_participants):
            seed = s.seed + 7919 * pi + k
            for m in PAPER_METHODS:
                tasks.append(
                    (k, m, Task(make[m], pop[pi], pool, (source,), target, proto, sd, seed))
                )
    errors = {m: np.zeros(len(pairs)) for m in PAPER_METHODS}
    for (k, m, _), curve in zip(tasks, run([t for *_, t in tasks]), strict=True):
        errors[m][k] += curve[1] / s.pair_participants
    return pairs, errors


def fig6(
    pool: EnvironmentPool, pop: Population, s: Settings, sd: Array, run: Runner
) -> dict[str, dict[str, Array]]:
    """Mean loss curves for narrow street → park and river → park."""
    make = defaults(s.gp_iterations, s.nn_iterations)
    proto = Protocol(train_per_scene=s.pair_train, test=s.protocol.test, updates=10)
    tasks: list[tuple[str, str, Task]] = []
    for source in ("narrow_street", "river"):
        if source not in pool.scenes or "park" not in pool.scenes:
            continue
        title = f"{source} → park"
        for pi in range(max(2, s.pair_participants)):
            for m in TRACE_METHODS:
                tasks.append(
                    (title, m, Task(make[m], pop[pi], pool, (source,), "park", proto, sd, pi))
                )
    runs: dict[str, dict[str, list[Array]]] = {}
    for (title, m, _), curve in zip(tasks, run([t for *_, t in tasks]), strict=True):
        runs.setdefault(title, {}).setdefault(m, []).append(curve)
    return {t: {m: np.mean(c, axis=0) for m, c in r.items()} for t, r in runs.items()}


def _tsne(pool: EnvironmentPool, seed: int) -> tuple[Array, NDArray[np.str_]]:
    from sklearn.manifold import TSNE

    rng = np.random.default_rng(seed)
    idx = rng.choice(len(pool.X), size=min(800, len(pool.X)), replace=False)
    X = pool.X[idx]
    sd = X.std(0)
    xs = (X - X.mean(0)) / np.where(sd > 1e-12, sd, 1.0)
    perplexity = min(30.0, (len(idx) - 1) / 3.0)
    emb = TSNE(n_components=2, perplexity=perplexity, random_state=seed, init="pca").fit_transform(
        xs
    )
    return np.asarray(emb, dtype=np.float64), pool.scene[idx]


# ------------------------------------------------------------------ driver
def evaluate(
    out: Path,
    *,
    quick: bool,
    dataset: Path | None,
    variant: str,
    seed: int,
    settings: Settings | None = None,
    simulator_dataset: Path | None = None,
    jobs: int = 1,
) -> dict[str, Any]:
    """Run everything, write the figures, ``metrics.json`` and ``report.md``; return the metrics.

    ``settings`` overrides the sizes chosen by ``quick`` (tests use tiny ones);
    ``simulator_dataset`` adds :func:`simulator_descriptors` on that file; ``jobs``
    worker processes compute the curves (1: this process).
    """
    out.mkdir(parents=True, exist_ok=True)
    s = settings if settings is not None else settings_for(quick, variant, seed)
    started = time.perf_counter()
    pool = load_pool(dataset) if dataset is not None else synthetic_pool(s.per_scene, seed)
    s = replace(s, targets=tuple(t for t in s.targets if t in pool.scenes))
    with runner(jobs) as run:
        results, sds = _worlds(pool, s, run)
        pop = _population(s, "logit")
        sd = sds["logit"] if "logit" in sds else population_sd(pop, pool)
        pairs, errors = fig5b(pool, pop, s, sd, run)
        panels = fig6(pool, pop, s, sd, run)
        sim_section: dict[str, Any] | None = None
        if dataset is not None:
            sim_section = {"source": str(dataset), "same_as_main": True}
        elif simulator_dataset is not None:
            sim_section = simulator_descriptors(simulator_dataset, settings=s, run=run)
    sim = scene_similarity(pool)
    index = {name: i for i, name in enumerate(pool.scenes)}
    pair_sim = np.array([sim[index[a], index[b]] for a, b in pairs])
    rho = {m: float(spearmanr(pair_sim, errors[m]).statistic) for m in PAPER_METHODS}
    for world, r in results.items():
        summary = {m: mean_and_interval(r.curves[m]) for m in METHODS}
        name = "fig5a_loss.png" if world == "logit" else f"fig5a_loss_{world}.png"
        figures.loss_curves(out / name, summary, world=world)
    figures.similarity_scatter(out / "fig5b_similarity.png", pair_sim, errors, rho)
    emb, emb_scenes = _tsne(pool, seed)
    figures.tsne(out / "fig5c_tsne.png", emb, emb_scenes, pool.scenes)
    figures.similarity_matrix(out / "fig5d_similarity_matrix.png", sim, pool.scenes)
    if panels:
        figures.traces(out / "fig6_traces.png", panels)
    metrics = _metrics(s, pool, dataset, results, rho, pairs, pair_sim, errors, panels, sim)
    metrics["simulator_descriptors"] = sim_section
    metrics["elapsed_s"] = time.perf_counter() - started
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    from models.research.report import write_report

    write_report(out / "report.md", metrics)
    return metrics


def _targets(worlds: dict[str, dict[str, Any]], rho: dict[str, float], k: int) -> dict[str, Any]:
    """The paper's targets (logit world) and "PLBA beats the scene mean after 5 updates"."""
    out: dict[str, Any] = {}
    if "logit" in worlds:
        loss = worlds["logit"]["loss_after_updates"]
        best_paper = min(loss["linear"][k], loss["nn"][k])
        out["plba_over_best_baseline_at_5"] = loss["plba"][k] / best_paper
        out["plba_at_5_le_third_of_best_baseline"] = loss["plba"][k] <= best_paper / 3.0
    out["plba_spearman_negative"] = rho["plba"] < 0
    out["plba_over_scene_mean_at_5"] = {}
    out["plba_over_best_of_all_baselines_at_5"] = {}
    for world in WORLDS:
        if world not in worlds:
            out[f"plba_beats_scene_mean_at_5_{world}"] = None
            continue
        loss = worlds[world]["loss_after_updates"]
        best = min(BASELINES, key=lambda m: loss[m][k])
        out["plba_over_scene_mean_at_5"][world] = loss["plba"][k] / loss["scene_mean"][k]
        out["plba_over_best_of_all_baselines_at_5"][world] = {
            "baseline": best,
            "ratio": loss["plba"][k] / loss[best][k],
        }
        out[f"plba_beats_scene_mean_at_5_{world}"] = loss["plba"][k] < loss["scene_mean"][k]
    flags = [out[f"plba_beats_scene_mean_at_5_{w}"] for w in WORLDS]
    out["plba_beats_scene_mean_at_5_both_worlds"] = (
        all(flags) if all(f is not None for f in flags) else None
    )
    return out


def _metrics(
    s: Settings,
    pool: EnvironmentPool,
    dataset: Path | None,
    results: dict[str, WorldResult],
    rho: dict[str, float],
    pairs: list[tuple[str, str]],
    pair_sim: Array,
    errors: dict[str, Array],
    panels: dict[str, dict[str, Array]],
    sim: Array,
) -> dict[str, Any]:
    worlds = {w: _world_metrics(r, s) for w, r in results.items()}
    main = worlds.get("logit", next(iter(worlds.values())))
    grid = grids(s.gp_iterations, s.nn_iterations)
    return {
        "loss_after_updates": main["loss_after_updates"],
        "loss_ci95": main["loss_ci95"],
        "ablation_loss_after_updates": {
            **main["ablation_loss_after_updates"],
            "linear_link": main["loss_after_updates"]["linear_link"],
        },
        "similarity_spearman": rho,
        "targets": _targets(worlds, rho, min(5, s.protocol.updates)),
        "worlds": worlds,
        "search": {
            "enabled": s.search,
            "grid": describe(grid),
            "validation_runs_per_target": s.validation_runs,
            "validation_participants": list(
                range(s.participants, s.participants + s.validation_runs)
            ),
            "score": "mean validation loss over 0 … updates, lowest wins",
        },
        "pairs": [
            {
                "source": a,
                "target": b,
                "similarity": float(x),
                **{m: float(errors[m][k]) for m in PAPER_METHODS},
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


def summary(metrics: dict[str, Any]) -> dict[str, Any]:
    """The headline numbers: loss after 0 / 1 / 5 / 10 updates per world and method, targets."""
    worlds = metrics["worlds"]
    picks = [k for k in (0, 1, 5, 10) if k < len(metrics["loss_after_updates"]["plba"])]
    return {
        "loss_after_0_1_5_10": {
            w: {m: [round(v["loss_after_updates"][m][k], 4) for k in picks] for m in METHODS}
            for w, v in worlds.items()
        },
        "targets": metrics["targets"],
        "elapsed_s": round(metrics["elapsed_s"], 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m models.research.evaluate", description=__doc__)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--quick", action="store_true", help="fewer runs (a few minutes)")
    parser.add_argument("--dataset", type=Path, default=None, help="sim.dataset .npz file")
    parser.add_argument(
        "--simulator-dataset",
        type=Path,
        default=None,
        help="also run Fig. 5A on this sim.dataset .npz ('Simulator descriptors' section)",
    )
    parser.add_argument("--variant", choices=("complex", "simple"), default="complex")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    # Hundreds of small fits: one thread each avoids thread contention on a
    # shared machine (this is the process entry point, not an import side effect).
    torch.set_num_threads(1)
    metrics = evaluate(
        args.out,
        quick=args.quick,
        dataset=args.dataset,
        variant=args.variant,
        seed=args.seed,
        simulator_dataset=args.simulator_dataset,
        jobs=args.jobs,
    )
    print(json.dumps(summary(metrics), indent=1))
    print(f"wrote {args.out / 'report.md'}, {args.out / 'metrics.json'} and figures")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
