"""PLBA's learning core: preference GP, ridge, the hierarchy, query policy, simulated participants.

Public surface (what the console imports)::

    from models import PreferenceGP, LinearPreference, QueryPolicy, Prediction
    from models import HierarchicalPreference  # population + per-participant effects
    from models import presets                 # the console's model, built in one place

The research harness (the paper's evaluation, the benchmark, the baselines only it
uses, figures and reports) is :mod:`models.research`; it needs the ``research``
extra (matplotlib, scikit-learn, tqdm) and the console never imports it.
"""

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
