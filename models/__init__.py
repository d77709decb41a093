"""PLBA's learning core: preference GP, baselines, query policy, simulated participants.

Public surface::

    from models import PreferenceGP, LinearPreference, NeuralPreference, QueryPolicy, Prediction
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
from models.linear import LinearPreference
from models.neural import NeuralPreference
from models.participants import Participant, Population
from models.query import QueryPolicy, calibrate, normalised_variance

__all__ = [
    "BEHAVIOUR_NAMES",
    "BEHAVIOUR_RANGES",
    "SCENES",
    "LinearPreference",
    "ModelError",
    "NeuralPreference",
    "NotFittedError",
    "Participant",
    "Population",
    "Prediction",
    "PreferenceGP",
    "PreferenceModel",
    "QueryPolicy",
    "behaviour_prior_sd",
    "calibrate",
    "normalised_variance",
]
