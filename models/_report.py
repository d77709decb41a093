"""``report.md`` of :mod:`models.evaluate`: the figures and the numbers behind them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models._figures import LABELS

METHODS = ("plba", "linear", "nn")


def _loss_table(metrics: dict[str, Any]) -> list[str]:
    loss = metrics["loss_after_updates"]
    lo, hi = (
        {m: metrics["loss_ci95"][m][0] for m in METHODS},
        {m: metrics["loss_ci95"][m][1] for m in METHODS},
    )
    rows = ["| updates | " + " | ".join(LABELS[m] for m in METHODS) + " |"]
    rows.append("|---" * (len(METHODS) + 1) + "|")
    for k in range(len(loss["plba"])):
        cells = [f"{loss[m][k]:.4f} [{lo[m][k]:.4f}, {hi[m][k]:.4f}]" for m in METHODS]
        rows.append(f"| {k} | " + " | ".join(cells) + " |")
    return rows


def _ablation(metrics: dict[str, Any]) -> list[str]:
    """What the logit link of the bounded behaviours alone is worth (same runs as Fig. 5A)."""
    ab = metrics.get("ablation_loss_after_updates")
    if not ab:
        return []
    loss = metrics["loss_after_updates"]
    rows = {
        "PLBA (SVGP, logit link; the default)": loss["plba"],
        "PLBA without the link": ab["plba_no_link"],
        "linear (ridge), as in the table above": loss["linear"],
        "linear (ridge) with the link": ab["linear_link"],
    }
    return [
        "Ablation of the logit link (same runs; loss after 0 / 1 / 5 / 10 updates):",
        "",
        "| model | 0 | 1 | 5 | 10 |",
        "|---|---|---|---|---|",
        *[
            f"| {k} | " + " | ".join(f"{v[i]:.4f}" for i in (0, 1, 5, 10)) + " |"
            for k, v in rows.items()
        ],
        "",
    ]


def _met(flag: bool) -> str:
    return "met" if flag else "not met"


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
        f"Fig. 5A runs: {s['participants']} participants × {len(s['targets'])} unseen targets, "
        f"{s['protocol']['train_per_scene']} answers per source scene, "
        f"{s['protocol']['test']} held-out target places. GP iterations: {s['gp_iterations']}.",
        "",
        "L2 loss: squared error against the participant's noiseless preference, each output "
        "divided by its population standard deviation, averaged over outputs and places.",
        "",
        "## Fig. 5A: loss against updates in an unseen environment",
        "",
        "![Fig. 5A](fig5a_loss.png)",
        "",
        "Mean [95 % interval] over participant × target runs:",
        "",
        *_loss_table(metrics),
        "",
        f"PLBA's loss after 5 updates is {t['plba_over_best_baseline_at_5']:.2f} × the better "
        f"baseline's (target ≤ 0.33: {_met(t['plba_at_5_le_third_of_best_baseline'])}).",
        "",
        *_ablation(metrics),
        "## Fig. 5B: adaptation error after one update against environment similarity",
        "",
        "![Fig. 5B](fig5b_similarity.png)",
        "",
        "| method | Spearman ρ (similarity, error) |",
        "|---|---|",
        *[f"| {LABELS[m]} | {rho[m]:.3f} |" for m in METHODS],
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
            for m in METHODS:
                c = curves[m]
                lines.append(
                    f"| {title} | {LABELS[m]} | "
                    + " / ".join(f"{c[k]:.4f}" for k in (0, 1, 5, 10))
                    + " |"
                )
        lines.append("")
    lines.append(f"Elapsed: {metrics['elapsed_s']:.0f} s.")
    path.write_text("\n".join(lines) + "\n")
