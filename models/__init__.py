"""PLBA's learning core: preference GP, ridge, the hierarchy, query policy, simulated participants.

Public surface (what the console imports)::

    from models import PreferenceGP, LinearPreference, QueryPolicy, Prediction
    from models import HierarchicalPreference  # population + per-participant effects
    from models import presets                 # the console's model, built in one place

The names are loaded on first use (PEP 562), so that a process that needs only the
query policy (``models.query``: numpy alone, as a session worker on Ray) never loads
torch and GPyTorch by importing this package.

The research harness (the paper's evaluation, the benchmark, the baselines only it
uses, figures and reports) is :mod:`models.research`; it needs the ``research``
extra (matplotlib, scikit-learn, tqdm) and the console never imports it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from models.base import (
        BEHAVIOUR_NAMES,
        BEHAVIOUR_RANGES,
        ModelError,
        NotFittedError,
        Prediction,
        PreferenceModel,
        behaviour_prior_sd,
    )
    from models.environments import SCENES
    from models.gp import PreferenceGP
    from models.hierarchy import HierarchicalPreference, KernelSpec, PersonalPrediction
    from models.linear import LinearPreference
    from models.participants import Participant, Population
    from models.query import QueryPolicy, calibrate_threshold

_HOMES = {
    "BEHAVIOUR_NAMES": "models.base",
    "BEHAVIOUR_RANGES": "models.base",
    "ModelError": "models.base",
    "NotFittedError": "models.base",
    "Prediction": "models.base",
    "PreferenceModel": "models.base",
    "behaviour_prior_sd": "models.base",
    "SCENES": "models.environments",
    "PreferenceGP": "models.gp",
    "HierarchicalPreference": "models.hierarchy",
    "KernelSpec": "models.hierarchy",
    "PersonalPrediction": "models.hierarchy",
    "LinearPreference": "models.linear",
    "Participant": "models.participants",
    "Population": "models.participants",
    "QueryPolicy": "models.query",
    "calibrate_threshold": "models.query",
}
"""Where each public name lives (imported when it is first asked for)."""

__all__ = [
    "BEHAVIOUR_NAMES",
    "BEHAVIOUR_RANGES",
    "SCENES",
    "HierarchicalPreference",
    "KernelSpec",
    "LinearPreference",
    "ModelError",
    "NotFittedError",
    "Participant",
    "PersonalPrediction",
    "Population",
    "Prediction",
    "PreferenceGP",
    "PreferenceModel",
    "QueryPolicy",
    "behaviour_prior_sd",
    "calibrate_threshold",
]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'models' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value
