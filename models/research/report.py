"""``report.md`` of :mod:`models.research.evaluate`: the figures and the numbers behind them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models.research.figures import LABELS, WORLD_TITLES

METHODS = ("plba", "scene_mean", "population_prior", "linear_link", "linear", "nn")
PAPER_METHODS = ("plba", "linear", "nn")
GRID_TEXT = {
    "plba": "its population GP's fit iterations {n/2, n} × noise-slope prior sd τ {0.1, 0.3}",
    "linear_link": "ridge penalty α {0.1, 1, 10, 100}",
    "linear": "ridge penalty α {0.1, 1, 10, 100}",
    "nn": "hidden width {32, 64} × Adam iterations {n/2, n}",
    "scene_mean": "none",
    "population_prior": "none",
}
WORLD_TEXT = {
    "logit": (
        "the participants of `models.participants` as before: a smooth population trend "
        "of the place's descriptors, scaled and shifted per person, squashed into each "
        "range; answer noise in that logit space (PLBA's own assumptions)."
    ),
    "misspecified": (
        '`Population.sample(..., world="misspecified")`: answer noise added in raw '
        "behaviour units and clipped to the ranges; preferences a step function of the "
        "place (the nearest archetype's scene only, plus the person's offsets), constant "
        "within a scene and discontinuous between scenes; 30 % of the people dissent "
        "from the pool's trend on two behaviours (gain negated or × 2.5)."
    ),
}


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4f}"


def _loss_table(world: dict[str, Any], methods: tuple[str, ...] = METHODS) -> list[str]:
    loss, ci = world["loss_after_updates"], world["loss_ci95"]
    rows = ["| updates | " + " | ".join(LABELS[m] for m in methods) + " |"]
    rows.append("|---" * (len(methods) + 1) + "|")
    for k in range(len(loss["plba"])):
        cells = [f"{loss[m][k]:.4f} [{ci[m][0][k]:.4f}, {ci[m][1][k]:.4f}]" for m in methods]
        rows.append(f"| {k} | " + " | ".join(cells) + " |")
    return rows


def _by_target(world: dict[str, Any]) -> list[str]:
    """Loss after 5 updates per target: where PLBA wins and where it loses to the scene mean."""
    rows = [
        "| target | " + " | ".join(LABELS[m] for m in METHODS) + " | PLBA < scene mean |",
        "|---" * (len(METHODS) + 2) + "|",
    ]
    for target, v in world["loss_at_5_by_target"].items():
        cells = [f"{v[m]:.4f}" for m in METHODS]
        rows.append(
            f"| {target} | " + " | ".join(cells) + f" | {_yes(v['plba'] < v['scene_mean'])} |"
        )
    return rows


def _yes(flag: bool | None) -> str:
    return "n/a" if flag is None else ("yes" if flag else "**no**")


def _met(flag: bool | None) -> str:
    return "n/a" if flag is None else ("met" if flag else "**not met**")


def _world_section(name: str, world: dict[str, Any], targets: dict[str, Any]) -> list[str]:
    d = world["plba_minus_scene_mean_at_5"]
    figure = "fig5a_loss.png" if name == "logit" else f"fig5a_loss_{name}.png"
    ratio = targets["plba_over_scene_mean_at_5"].get(name)
    best = targets["plba_over_best_of_all_baselines_at_5"].get(name)
    lines = [
        f"### {WORLD_TITLES.get(name, name).capitalize()}",
        "",
        f"World: {WORLD_TEXT.get(name, name)}",
        "",
        f"![Fig. 5A, {name}]({figure})",
        "",
        "Mean [95 % interval] over participant × target runs:",
        "",
        *_loss_table(world),
        "",
        f"After 5 updates PLBA's loss is {_fmt(ratio)} × the scene mean's "
        f"(PLBA − scene mean, paired over the same runs: {d['mean']:+.4f} "
        f"[{d['ci95'][0]:+.4f}, {d['ci95'][1]:+.4f}]; PLBA lower in {d['runs_plba_better']} "
        f"of {d['runs']} runs). The best baseline after 5 updates is "
        f"{LABELS[best['baseline']] if best else 'n/a'} "
        f"(PLBA {best['ratio']:.2f} × its loss)."
        if best
        else "",
        "",
        "Loss after 5 updates per unseen target (mean over participants):",
        "",
        *_by_target(world),
        "",
        *_ablation(world),
    ]
    groups = world.get("loss_at_5_by_group")
    if groups:
        lines += [
            f"Dissenters among the evaluated participants: pids {world['dissenters']}. "
            "Loss after 5 updates by group:",
            "",
            "| group | " + " | ".join(LABELS[m] for m in METHODS) + " |",
            "|---" * (len(METHODS) + 1) + "|",
            *[
                f"| {g} | " + " | ".join(f"{v[m]:.4f}" for m in METHODS) + " |"
                for g, v in groups.items()
            ],
            "",
        ]
    return lines


def _ablation(world: dict[str, Any]) -> list[str]:
    """What the hierarchy and the logit link are worth (same runs as the table above)."""
    ab = world.get("ablation_loss_after_updates")
    if not ab or "plba_gp" not in ab:
        return []
    loss = world["loss_after_updates"]
    rows = {
        "PLBA (the console's hierarchy, scene identity among the inputs; the default)": loss[
            "plba"
        ],
        "PLBA's population GP alone on the features (the paper's PLBA)": ab["plba_gp"],
        **({"that GP without the logit link": ab["plba_no_link"]} if "plba_no_link" in ab else {}),
        "linear (ridge), as in the table above": loss["linear"],
        "linear (ridge) with the link, as in the table above": loss["linear_link"],
    }
    picks = [k for k in (0, 1, 5, 10) if k < len(loss["plba"])]
    return [
        "Ablation (same runs, PLBA's chosen hyperparameters; loss after "
        + " / ".join(str(k) for k in picks)
        + " updates):",
        "",
        "| model | " + " | ".join(str(k) for k in picks) + " |",
        "|---" * (len(picks) + 1) + "|",
        *[f"| {k} | " + " | ".join(f"{v[i]:.4f}" for i in picks) + " |" for k, v in rows.items()],
        "",
    ]


def _search(metrics: dict[str, Any]) -> list[str]:
    search = metrics["search"]
    s = metrics["settings"]
    lines = [
        "## Hyperparameter search",
        "",
        "Every tuned method gets the same budget: 4 configurations, each scored on the same "
        f"{search['validation_runs_per_target']} validation runs per unseen target. A "
        "validation run holds out one of the *source* scenes as a pseudo-target (the model is "
        "fitted on the remaining sources and adapted to it with the same protocol, the same "
        "rows and the same answers for every method), answered by validation participants "
        f"(pids {search['validation_participants']}) who are not among the evaluated ones. "
        "The configuration with the lowest mean validation loss over 0 … "
        f"{s['protocol']['updates']} updates is used for that target. The target scene is "
        "never seen. Fig. 5B and Fig. 6 use the defaults, as in the paper."
        + ("" if search["enabled"] else " **This run skipped the search (defaults only).**"),
        "",
        f"n = {s['gp_iterations']} GP iterations and {s['nn_iterations']} MLP iterations in "
        "this run.",
        "",
        "| method | grid | configurations |",
        "|---|---|---|",
        *[f"| {LABELS[m]} | {GRID_TEXT[m]} | {'; '.join(search['grid'][m])} |" for m in METHODS],
        "",
        "Chosen configuration (number of unseen targets it was chosen for):",
        "",
        "| world | method | chosen |",
        "|---|---|---|",
    ]
    for world, w in metrics["worlds"].items():
        chosen = w["hyperparameters"]["chosen"]
        for m in ("plba", "linear_link", "linear", "nn"):
            counts: dict[str, int] = {}
            for per_target in chosen.values():
                counts[per_target[m]] = counts.get(per_target[m], 0) + 1
            text = "; ".join(f"{k} ({v})" for k, v in sorted(counts.items(), key=lambda x: -x[1]))
            lines.append(f"| {world} | {LABELS[m]} | {text} |")
    return [*lines, ""]


def _simulator(metrics: dict[str, Any]) -> list[str]:
    sec = metrics.get("simulator_descriptors")
    lines = ["## Simulator descriptors", ""]
    if sec is None:
        return [
            *lines,
            "Not run in this report. `python -m models.research.evaluate --out DIR "
            "--simulator-dataset FILE` (or `models.research.evaluate.simulator_descriptors(path, "
            "settings=...)`) runs Fig. 5A in both worlds, with every method and the same "
            "search, on a `python -m sim.dataset` file; `--dataset FILE` runs the whole "
            "report on it.",
            "",
        ]
    if sec.get("same_as_main"):
        return [
            *lines,
            f"This whole report runs on `{sec['source']}`: the Fig. 5A tables above are the "
            "simulator-descriptor tables.",
            "",
        ]
    lines += [
        f"Fig. 5A on `{sec['source']}` ({sec['rows']} places, {len(sec['features'])} features: "
        f"{', '.join(sec['features'])}); targets {', '.join(sec['targets'])}; same methods, "
        "protocol and search as above.",
        "",
    ]
    for world, w in sec["worlds"].items():
        lines += [
            f"### {WORLD_TITLES.get(world, world).capitalize()} (simulator descriptors)",
            "",
            *_loss_table(w),
            "",
            f"After 5 updates PLBA's loss is {w['plba_over_scene_mean_at_5']:.2f} × the scene "
            "mean's.",
            "",
        ]
    return lines


def write_report(path: Path, metrics: dict[str, Any]) -> None:
    """Write the Markdown report next to the PNGs named in it."""
    s = metrics["settings"]
    t = metrics["targets"]
    rho = metrics["similarity_spearman"]
    lines = [
        "# PLBA evaluation (paper §IV, Fig. 5 and 6)",
        "",
        f"Participants: simulated, variant **{s['variant']}** (synthetic population, not the "
        f"paper's data). Features: {metrics['features']['source']} "
        f"({metrics['features']['rows']} places, {len(metrics['features']['names'])} features). "
        f"Fig. 5A runs: {s['participants']} participants × {len(s['targets'])} unseen targets "
        f"in each world ({', '.join(metrics['worlds'])}), "
        f"{s['protocol']['train_per_scene']} answers per source scene, "
        f"{s['protocol']['test']} held-out target places. GP iterations: up to "
        f"{s['gp_iterations']}.",
        "",
        "L2 loss: squared error against the participant's noiseless preference, each output "
        "divided by its world's population standard deviation, averaged over outputs and places.",
        "",
        "## Targets",
        "",
        "| target | value | |",
        "|---|---|---|",
        *[
            f"| after 5 updates PLBA beats the scene mean, {w} world | "
            f"{_fmt(t['plba_over_scene_mean_at_5'].get(w))} × | "
            f"{_met(t.get(f'plba_beats_scene_mean_at_5_{w}'))} |"
            for w in ("logit", "misspecified")
        ],
        f"| … in both worlds | | {_met(t['plba_beats_scene_mean_at_5_both_worlds'])} |",
    ]
    if "plba_over_best_baseline_at_5" in t:
        lines.append(
            "| paper: PLBA ≤ ⅓ × the better of ridge and the MLP after 5 updates (logit) | "
            f"{t['plba_over_best_baseline_at_5']:.2f} × | "
            f"{_met(t['plba_at_5_le_third_of_best_baseline'])} |"
        )
    lines += [
        f"| paper: Spearman ρ(similarity, PLBA error) < 0 | {rho['plba']:.3f} | "
        f"{_met(t['plba_spearman_negative'])} |",
        "",
        "The baselines: **scene mean** predicts the mean of the first k answers in the new "
        "scene (k = updates so far) and, before the first, the population prior; "
        "**population prior** predicts the mean of the participant's answers in the other "
        "(source) scenes and ignores the new scene's answers: what one would say knowing "
        "nothing of it. Neither uses the target scene's held-out places or any other "
        "participant. Ridge with the logit link is PLBA's link on a linear model. **PLBA** "
        "is the model the console flies (`models.presets.HierarchicalPLBA`): a population "
        "GP with the logit link (PLBA's SVGP) trained on the participant's answers in the "
        "source scenes, plus a participant effect (an exact GP with fixed hyperparameters) "
        "that takes the answers in the new scene, with the scene identity among the inputs "
        "(one indicator per scene, standardised over the pool's places like the console's "
        "descriptors over the site; the target's indicator is set only at its own places, "
        "never in training). The scene mean uses the same knowledge: which answers come "
        "from the new scene. Ridge and the MLP see the features only, as in the paper.",
        "",
        "## Fig. 5A: loss against updates in an unseen environment",
        "",
    ]
    for world, w in metrics["worlds"].items():
        lines += _world_section(world, w, t)
    lines += _search(metrics)
    lines += [
        "## Fig. 5B: adaptation error after one update against environment similarity",
        "",
        "![Fig. 5B](fig5b_similarity.png)",
        "",
        "| method | Spearman ρ (similarity, error) |",
        "|---|---|",
        *[f"| {LABELS[m]} | {rho[m]:.3f} |" for m in PAPER_METHODS],
        "",
        f"Target PLBA ρ < 0: {_met(t['plba_spearman_negative'])}.",
        "",
        "## Fig. 5C: t-SNE of the environment features",
        "",
        "![Fig. 5C](fig5c_tsne.png)",
        "",
        "## Fig. 5D: environment similarity",
        "",
        "![Fig. 5D](fig5d_similarity_matrix.png)",
        "",
        "Similarity: RBF of the distance between scene means of the standardised features "
        "(median-distance scale).",
        "",
    ]
    if metrics["fig6"]:
        lines += ["## Fig. 6: adaptation traces", "", "![Fig. 6](fig6_traces.png)", ""]
        lines += ["| trace | method | loss after 0 / 1 / 5 / 10 updates |", "|---|---|---|"]
        for title, curves in metrics["fig6"].items():
            for m, c in curves.items():
                lines.append(
                    f"| {title} | {LABELS[m]} | "
                    + " / ".join(f"{c[k]:.4f}" for k in (0, 1, 5, 10))
                    + " |"
                )
        lines.append("")
    lines += _simulator(metrics)
    lines.append(f"Elapsed: {metrics['elapsed_s']:.0f} s.")
    path.write_text("\n".join(lines) + "\n")
