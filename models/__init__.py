"""PLBA's learning core: preference GP, baselines, query policy, simulated participants.

Public surface::

    from models import PreferenceGP, LinearPreference, NeuralPreference, QueryPolicy, Prediction
    from models import HierarchicalPreference  # population + per-participant effects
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
from models.neural import NeuralPreference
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
    "NeuralPreference",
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
