"""models.evaluate end to end at toy sizes on a sim.dataset-style file: every output is written."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from models.environments import SCENES, features_from_descriptors, sample_descriptors
from models.evaluate import Settings, evaluate
from models.experiments import Protocol

TINY = Settings(
    participants=1,
    targets=("park",),
    pair_participants=1,
    pairs_per_source=1,
    gp_iterations=3,
    nn_iterations=3,
    per_scene=14,
    protocol=Protocol(train_per_scene=3, test=4, updates=10),
    pair_train=3,
    variant="complex",
    seed=0,
)
FILES = (
    "fig5a_loss.png",
    "fig5b_similarity.png",
    "fig5c_tsne.png",
    "fig5d_similarity_matrix.png",
    "fig6_traces.png",
    "metrics.json",
    "report.md",
)


def _check(out: Path) -> dict[str, Any]:
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    metrics = json.loads((out / "metrics.json").read_text())
    for method in ("plba", "linear", "nn"):
        assert len(metrics["loss_after_updates"][method]) == 11
        assert np.isfinite(metrics["similarity_spearman"][method])
    for ablation in ("plba_no_link", "linear_link"):
        assert len(metrics["ablation_loss_after_updates"][ablation]) == 11
    report = (out / "report.md").read_text()
    assert "fig5a_loss.png" in report and "Ablation of the logit link" in report
    return metrics


def test_evaluate_with_a_sim_dataset_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    z = np.concatenate([sample_descriptors(s, 14, rng) for s in SCENES])
    X = features_from_descriptors(z, rng)[:, :9]  # a different feature set than the generator's
    path = tmp_path / "dataset.npz"
    names = np.array([f"feature_{i}" for i in range(9)])
    np.savez(path, X=X, scene=np.repeat(np.array(SCENES), 14), feature_names=names)
    out = tmp_path / "out"
    metrics = evaluate(out, quick=True, dataset=path, variant="simple", seed=0, settings=TINY)
    assert metrics["features"]["names"][0] == "feature_0"
    assert _check(out)["settings"] == json.loads(json.dumps(metrics["settings"]))
