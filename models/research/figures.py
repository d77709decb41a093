"""Matplotlib (Agg) figures of the evaluation: Fig. 5A-D and Fig. 6 of the paper."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
COLOURS = {
    "plba": "tab:green",
    "linear": "tab:blue",
    "nn": "tab:orange",
    "scene_mean": "tab:red",
    "population_prior": "tab:gray",
    "linear_link": "tab:purple",
    "plba_no_link": "tab:olive",
    "plba_gp": "tab:cyan",
}
LABELS = {
    "plba": "PLBA (console hierarchy)",
    "linear": "linear (ridge)",
    "nn": "neural network",
    "scene_mean": "scene mean of the first k answers",
    "population_prior": "population prior (other scenes' mean)",
    "linear_link": "ridge with the logit link",
    "plba_no_link": "PLBA's GP without the link",
    "plba_gp": "PLBA's GP alone (paper)",
}
WORLD_TITLES = {"logit": "well-specified (logit) world", "misspecified": "misspecified world"}


def loss_curves(
    path: Path, curves: Mapping[str, tuple[Array, Array, Array]], world: str = "logit"
) -> None:
    """Fig. 5A: mean and 95 % interval of L2 loss against the number of updates."""
    fig, ax = plt.subplots(figsize=(6.5, 4.6))
    for name, (mean, lo, hi) in curves.items():
        steps = np.arange(mean.size)
        ax.plot(steps, mean, marker="o", ms=3, color=COLOURS[name], label=LABELS[name])
        ax.fill_between(steps, lo, hi, color=COLOURS[name], alpha=0.2)
    ax.set_yscale("log")
    ax.set_xlabel("updates in the unseen environment")
    ax.set_ylabel("test L2 loss (population-sd units)")
    ax.set_title(f"Fig. 5A: unseen environment, {WORLD_TITLES.get(world, world)}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def similarity_scatter(
    path: Path, similarity: Array, errors: Mapping[str, Array], rho: Mapping[str, float]
) -> None:
    """Fig. 5B: adaptation error after one update against source–target similarity."""
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for name, err in errors.items():
        label = f"{LABELS[name]} (ρ = {rho[name]:.2f})"
        ax.scatter(similarity, err, s=14, color=COLOURS[name], alpha=0.7, label=label)
        order = np.argsort(similarity)
        fit = np.polyfit(similarity, err, 1)
        ax.plot(similarity[order], np.polyval(fit, similarity[order]), color=COLOURS[name])
    ax.set_xlabel("similarity of source and target environment")
    ax.set_ylabel("L2 loss after one update")
    ax.set_title("Fig. 5B: adaptation error vs environment similarity")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def tsne(path: Path, embedding: Array, scenes: NDArray[np.str_], names: Sequence[str]) -> None:
    """Fig. 5C: 2-D t-SNE embedding of the features, coloured by scene."""
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    cmap = plt.get_cmap("tab10")
    for i, scene in enumerate(names):
        sel = scenes == scene
        ax.scatter(embedding[sel, 0], embedding[sel, 1], s=8, color=cmap(i), label=scene)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title("Fig. 5C: t-SNE of environment features")
    ax.legend(fontsize=7, markerscale=2, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def similarity_matrix(path: Path, similarity: Array, names: Sequence[str]) -> None:
    """Fig. 5D: scene-by-scene similarity matrix."""
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    im = ax.imshow(similarity, cmap="viridis", vmin=0.0, vmax=1.0)
    ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    for i in range(len(names)):
        for j in range(len(names)):
            ax.text(j, i, f"{similarity[i, j]:.2f}", ha="center", va="center", fontsize=6)
    fig.colorbar(im, ax=ax)
    ax.set_title("Fig. 5D: environment similarity")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def traces(path: Path, panels: Mapping[str, Mapping[str, Array]]) -> None:
    """Fig. 6: loss against updates for two source → target adaptations."""
    fig, axes = plt.subplots(1, len(panels), figsize=(9, 3.5), sharey=True)
    for ax, (title, curves) in zip(np.atleast_1d(axes), panels.items(), strict=True):
        for name, curve in curves.items():
            ax.plot(np.arange(curve.size), curve, marker="o", ms=3, color=COLOURS[name])
        ax.set_title(title)
        ax.set_xlabel("updates in target")
        ax.set_yscale("log")
    np.atleast_1d(axes)[0].set_ylabel("test L2 loss")
    fig.legend([LABELS[n] for n in next(iter(panels.values()))], loc="upper right", fontsize=8)
    fig.suptitle("Fig. 6: adaptation traces")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
