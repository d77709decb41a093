"""The methods :mod:`models.research.evaluate` compares and the hyperparameter grid of each.

A :class:`Spec` names a method and its hyperparameters and builds a fresh model
from a seed (it is a :data:`models.research.experiments.ModelFactory` that pickles, so
the evaluation can run in worker processes). :func:`grids` gives every tuned
method the same number of configurations (:data:`GRID_SIZE`), so each gets the
same budget of validation fits; the naive baselines have no hyperparameters.
The configurations are chosen by :func:`models.research.experiments.select` on a
validation split of the source scenes (never the target).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from models.base import PreferenceModel, behaviour_bounds, behaviour_prior_sd
from models.environments import SCENES
from models.gp import PreferenceGP
from models.linear import LinearPreference
from models.presets import HierarchicalPLBA
from models.research.naive import PopulationPrior, SceneMean
from models.research.neural import NeuralPreference

Param = int | float | bool

KINDS = (
    "plba",
    "plba_gp",
    "plba_no_link",
    "linear",
    "linear_link",
    "nn",
    "scene_mean",
    "population_prior",
)
GRID_SIZE = 4
"""Configurations per tuned method (the same validation budget for each)."""
RIDGE_ALPHAS = (0.1, 1.0, 10.0, 100.0)
GP_NOISE_PRIOR_SDS = (0.1, 0.3)
NN_HIDDEN = (32, 64)


@dataclass(frozen=True)
class Spec:
    """A method (one of :data:`KINDS`) and its hyperparameters; call with a seed for a model.

    ``plba`` is the console's model (:class:`~models.presets.HierarchicalPLBA`:
    the population GP with the logit link plus a participant effect, with the
    scene identity among its inputs, see :attr:`scene_inputs`); its
    hyperparameters are those of the population GP. ``plba_gp`` is that GP alone
    on the features (no scene identity, no participant effect: the paper's PLBA),
    ``plba_no_link`` the same without the logit link; both get ``output_scale``
    the uniform spread of each range. ``linear_link`` is ridge through the link.
    """

    kind: str
    params: tuple[tuple[str, Param], ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}; got {self.kind!r}")

    @property
    def kwargs(self) -> dict[str, Param]:
        return dict(self.params)

    def label(self) -> str:
        """``"alpha=10"``-style text of the hyperparameters (``"-"`` for none)."""
        return ", ".join(f"{k}={v:g}" for k, v in self.params) or "-"

    def with_kind(self, kind: str) -> Spec:
        return Spec(kind, self.params)

    @property
    def scene_inputs(self) -> bool:
        """Whether the model sees the scene identity (the console's model does)."""
        return self.kind == "plba"

    def __call__(self, seed: int) -> PreferenceModel:
        kw: dict[str, Any] = self.kwargs
        bounds = behaviour_bounds()
        if self.kind == "plba":
            return HierarchicalPLBA(
                seed=seed,
                bounds=bounds,
                output_scale=behaviour_prior_sd(),
                num_scenes=len(SCENES),
                typical=True,
                **kw,
            )
        if self.kind == "plba_gp":
            return PreferenceGP(
                seed=seed, output_scale=behaviour_prior_sd(), output_bounds=bounds, **kw
            )
        if self.kind == "plba_no_link":
            return PreferenceGP(seed=seed, output_scale=behaviour_prior_sd(), **kw)
        if self.kind == "linear":
            return LinearPreference(seed=seed, **kw)
        if self.kind == "linear_link":
            return LinearPreference(seed=seed, output_bounds=bounds, **kw)
        if self.kind == "nn":
            return NeuralPreference(seed=seed, **kw)
        if self.kind == "scene_mean":
            return SceneMean(seed=seed)
        return PopulationPrior(seed=seed)


def defaults(gp_iterations: int, nn_iterations: int) -> dict[str, Spec]:
    """Each method at its library defaults (the iterations from the run's settings)."""
    return {
        "plba": Spec("plba", (("iterations", gp_iterations),)),
        "plba_gp": Spec("plba_gp", (("iterations", gp_iterations),)),
        "plba_no_link": Spec("plba_no_link", (("iterations", gp_iterations),)),
        "linear": Spec("linear"),
        "linear_link": Spec("linear_link"),
        "nn": Spec("nn", (("iterations", nn_iterations),)),
        "scene_mean": Spec("scene_mean"),
        "population_prior": Spec("population_prior"),
    }


def grids(gp_iterations: int, nn_iterations: int) -> dict[str, tuple[Spec, ...]]:
    """The configurations tried per method: :data:`GRID_SIZE` for each tuned one.

    PLBA: its population GP's fit iterations ``{n/2, n}`` × noise-slope prior sd
    ``{0.1, 0.3}``; the
    MLP ensemble: width ``{32, 64}`` × iterations ``{n/2, n}``; ridge (with and
    without the link): ``alpha`` in :data:`RIDGE_ALPHAS`. The library defaults are
    among them.
    """
    gp_its = (max(1, gp_iterations // 2), gp_iterations)
    nn_its = (max(1, nn_iterations // 2), nn_iterations)
    out: dict[str, tuple[Spec, ...]] = {
        "plba": tuple(
            Spec("plba", (("iterations", it), ("noise_prior_sd", tau)))
            for it in gp_its
            for tau in GP_NOISE_PRIOR_SDS
        ),
        "linear_link": tuple(Spec("linear_link", (("alpha", a),)) for a in RIDGE_ALPHAS),
        "linear": tuple(Spec("linear", (("alpha", a),)) for a in RIDGE_ALPHAS),
        "nn": tuple(
            Spec("nn", (("hidden", h), ("iterations", it))) for h in NN_HIDDEN for it in nn_its
        ),
        "scene_mean": (Spec("scene_mean"),),
        "population_prior": (Spec("population_prior"),),
    }
    for name, grid in out.items():
        if len(grid) not in (1, GRID_SIZE):
            raise AssertionError(f"{name} has {len(grid)} configurations")
    return out


def describe(grid: Mapping[str, tuple[Spec, ...]]) -> dict[str, list[str]]:
    """``{method: [config label, ...]}`` for the report."""
    return {m: [s.label() for s in specs] for m, specs in grid.items()}
