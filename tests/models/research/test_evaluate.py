"""models.research.evaluate end to end at toy sizes: every output is written, in both worlds."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from models.environments import SCENES, features_from_descriptors, sample_descriptors
from models.participants import DISSENTER_DIGITS
from models.research import evaluate as evaluate_module
from models.research.evaluate import (
    METHODS,
    Settings,
    evaluate,
    main,
    simulator_descriptors,
    summary,
)
from models.research.experiments import Protocol

pytestmark = pytest.mark.fast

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
    validation_runs=1,
)
FILES = (
    "fig5a_loss.png",
    "fig5a_loss_misspecified.png",
    "fig5b_similarity.png",
    "fig5c_tsne.png",
    "fig5d_similarity_matrix.png",
    "fig6_traces.png",
    "metrics.json",
    "report.md",
)
TARGET_FLAGS = (
    "plba_beats_scene_mean_at_5_logit",
    "plba_beats_scene_mean_at_5_misspecified",
    "plba_beats_scene_mean_at_5_both_worlds",
)


def _dataset(path: Path, per_scene: int = 14) -> Path:
    rng = np.random.default_rng(1)
    z = np.concatenate([sample_descriptors(s, per_scene, rng) for s in SCENES])
    X = features_from_descriptors(z, rng)[:, :9]  # a different feature set than the generator's
    names = np.array([f"feature_{i}" for i in range(9)])
    np.savez(path, X=X, scene=np.repeat(np.array(SCENES), per_scene), feature_names=names)
    return path


def _check(out: Path, participants: int = 1) -> dict[str, Any]:
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    for world in ("logit", "misspecified"):
        w = metrics["worlds"][world]
        for method in METHODS:
            assert len(w["loss_after_updates"][method]) == 11
            assert np.all(np.isfinite(w["loss_after_updates"][method]))
        # The population prior ignores the new scene; the scene mean starts from it.
        prior = w["loss_after_updates"]["population_prior"]
        assert np.allclose(prior, prior[0])
        assert w["loss_after_updates"]["scene_mean"][0] == pytest.approx(prior[0])
        chosen = w["hyperparameters"]["chosen"]["park"]
        assert chosen["plba"] in metrics["search"]["grid"]["plba"]
        assert len(w["hyperparameters"]["validation_loss"]["park"]["linear"]) == 4
    assert "dissenters" not in metrics["worlds"]["logit"]
    dissenters = [p for p in range(participants) if p % 10 in DISSENTER_DIGITS]
    assert metrics["worlds"]["misspecified"].get("dissenters", []) == dissenters
    for method in ("plba", "linear", "nn"):
        assert np.isfinite(metrics["similarity_spearman"][method])
    for ablation in ("plba_gp", "plba_no_link", "linear_link"):
        assert len(metrics["ablation_loss_after_updates"][ablation]) == 11
    for world in ("logit", "misspecified"):  # the paper's PLBA beside the console's
        ablations = metrics["worlds"][world]["ablation_loss_after_updates"]
        assert set(ablations) == ({"plba_gp", "plba_no_link"} if world == "logit" else {"plba_gp"})
        assert ablations["plba_gp"] != metrics["worlds"][world]["loss_after_updates"]["plba"]
    for flag in TARGET_FLAGS:
        assert isinstance(metrics["targets"][flag], bool)
    report = (out / "report.md").read_text()
    for text in (
        "fig5a_loss.png",
        "fig5a_loss_misspecified.png",
        "Ablation (same runs",
        "the paper's PLBA",
        "models.presets.HierarchicalPLBA",
        "## Hyperparameter search",
        "ridge penalty α {0.1, 1, 10, 100}",
        "## Simulator descriptors",
        "Misspecified world",
        "scene mean of the first k answers",
    ):
        assert text in report, text
    return metrics


@pytest.mark.slow
def test_evaluate_with_a_sim_dataset_file(tmp_path: Path) -> None:
    path = _dataset(tmp_path / "dataset.npz")
    out = tmp_path / "out"
    metrics = evaluate(out, quick=True, dataset=path, variant="simple", seed=0, settings=TINY)
    assert metrics["features"]["names"][0] == "feature_0"
    assert _check(out)["settings"] == json.loads(json.dumps(metrics["settings"]))
    assert metrics["simulator_descriptors"] == {"source": str(path), "same_as_main": True}
    assert set(summary(metrics)["loss_after_0_1_5_10"]) == {"logit", "misspecified"}


@pytest.mark.slow
def test_simulator_descriptor_hook_runs_the_same_methods_on_a_dataset(tmp_path: Path) -> None:
    path = _dataset(tmp_path / "sim.npz")
    section = simulator_descriptors(path, settings=TINY)
    assert section["source"] == str(path) and section["features"][0] == "feature_0"
    assert set(section["worlds"]) == {"logit", "misspecified"}
    for w in section["worlds"].values():
        assert set(w["loss_after_updates"]) == set(METHODS)
        assert np.isfinite(w["plba_over_scene_mean_at_5"])
    out = tmp_path / "out"
    tiny = Settings(**{**TINY.__dict__, "worlds": ("logit",), "search": False})
    metrics = evaluate(
        out,
        quick=True,
        dataset=None,
        variant="complex",
        seed=0,
        settings=tiny,
        simulator_dataset=path,
    )
    assert metrics["targets"]["plba_beats_scene_mean_at_5_misspecified"] is None
    assert metrics["targets"]["plba_beats_scene_mean_at_5_both_worlds"] is None
    assert metrics["search"]["enabled"] is False
    report = (out / "report.md").read_text()
    assert "(simulator descriptors)" in report and "skipped the search" in report


@pytest.mark.slow
def test_quick_cli_in_two_worker_processes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The command line end to end: its arguments reach the run, two worker processes
    share it, every output is written and the printed summary is the stored one. The
    run is sized to what this checks (the toy sizes, two participants: one per worker);
    the quick sizes themselves are the benchmark's business, not this test's."""
    sizes: list[tuple[bool, str, int]] = []

    def toy(quick: bool, variant: str, seed: int) -> Settings:
        sizes.append((quick, variant, seed))
        return Settings(**{**TINY.__dict__, "participants": 2, "variant": variant, "seed": seed})

    monkeypatch.setattr(evaluate_module, "settings_for", toy)
    argv = ["--out", str(tmp_path), "--quick", "--jobs", "2", "--variant", "simple"]
    assert main([*argv, "--seed", "4"]) == 0
    assert sizes == [(True, "simple", 4)]
    metrics = _check(tmp_path, participants=2)
    assert metrics["settings"]["seed"] == 4 and metrics["settings"]["variant"] == "simple"
    printed = capsys.readouterr().out
    assert json.loads(printed[: printed.rindex("}") + 1])["targets"] == metrics["targets"]
