"""The five preferred behaviours H of PLBA (paper §III-C, docs/method.md §1), and their words.

A :class:`Behaviour` is what the preference model predicts, what a person
corrects and what the behaviour adjuster turns into a safe formation. The order
of :data:`BEHAVIOUR_NAMES` is the column order of every ``(n, 5)`` array in the
project (model outputs, database rows, exports).

This module owns the behaviours' vocabulary: :data:`BEHAVIOURS` gives each one's
name, label, unit, range and slider step, :data:`FORMATION_PROTOTYPES` the formation
codes. Everything else reads them from here: the request schemas (``app.schemas``),
the 3D view's prompt, and the browser's forms through ``GET /api/vocabulary``;
``models`` and ``db``, which import nothing of ``sim``, are given the ranges by their
callers or are checked against these by the tests (``tests/app/test_vocabulary.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class FormationPrototype:
    """One formation prototype and its code on the formation axis.

    Attributes:
        name: identifier (``sim.formations`` builds its slots by this name).
        label: what a person reads.
        code: its value of the ``formation`` behaviour, in [0, 1].
    """

    name: str
    label: str
    code: float


FORMATION_PROTOTYPES: Final[tuple[FormationPrototype, ...]] = (
    FormationPrototype("column", "column", 0.0),
    FormationPrototype("diamond", "diamond", 0.3),
    FormationPrototype("wedge", "wedge", 0.5),
    FormationPrototype("ring", "ring", 0.7),
    FormationPrototype("line", "line abreast", 1.0),
)
"""The prototypes in order of their code (docs/method.md §1)."""


@dataclass(frozen=True, slots=True)
class BehaviourTerm:
    """How one behaviour is named, bounded and shown.

    Attributes:
        name: key in arrays, database columns (``pref_<name>``) and the API.
        label: what a form calls it, without its unit.
        unit: ``m``, ``m/s``, or ``code`` (the formation code has no physical unit).
        low: lower end of its range, in ``unit``.
        high: upper end of its range, in ``unit``.
        step: a slider's step, in ``unit``.
        meaning: one sentence for the codebook and the documentation.
    """

    name: str
    label: str
    unit: str
    low: float
    high: float
    step: float
    meaning: str

    @property
    def field_label(self) -> str:
        """The label with its unit, as a form field shows it ("Flying height (m)")."""
        return self.label if self.unit == "code" else f"{self.label} ({self.unit})"


BEHAVIOURS: Final[tuple[BehaviourTerm, ...]] = (
    BehaviourTerm(
        name="inner",
        label="Spacing between drones",
        unit="m",
        low=2.0,
        high=25.0,
        step=0.5,
        meaning="minimal distance between drones (coverage area)",
    ),
    BehaviourTerm(
        name="height",
        label="Flying height",
        unit="m",
        low=5.0,
        high=80.0,
        step=1.0,
        meaning="flying height above ground",
    ),
    BehaviourTerm(
        name="speed",
        label="Speed limit",
        unit="m/s",
        low=0.5,
        high=12.0,
        step=0.1,
        meaning="flying-speed cap h_speed",
    ),
    BehaviourTerm(
        name="safety",
        label="Distance to obstacles",
        unit="m",
        low=1.0,
        high=15.0,
        step=0.5,
        meaning="minimal distance between drones and obstacles",
    ),
    BehaviourTerm(
        name="formation",
        label="Formation (0 column … 1 line abreast)",
        unit="code",
        low=0.0,
        high=1.0,
        step=0.05,
        meaning="formation code: 0 column (single file) ... 1 line abreast",
    ),
)
"""Every behaviour, in the column order of behaviour arrays."""

BEHAVIOUR_NAMES: Final[tuple[str, ...]] = tuple(t.name for t in BEHAVIOURS)
"""Column order of behaviour arrays."""

BEHAVIOUR_TERMS: Final[dict[str, BehaviourTerm]] = {t.name: t for t in BEHAVIOURS}

BEHAVIOUR_UNITS: Final[dict[str, str]] = {t.name: t.unit for t in BEHAVIOURS}

BEHAVIOUR_MEANINGS: Final[dict[str, str]] = {t.name: t.meaning for t in BEHAVIOURS}

BEHAVIOUR_RANGES: Final[dict[str, tuple[float, float]]] = {
    t.name: (t.low, t.high) for t in BEHAVIOURS
}
"""Default (low, high) range of each behaviour, in its unit."""


@dataclass(frozen=True, slots=True)
class Behaviour:
    """One preferred behaviour H = {inner, height, speed, safety, formation}.

    Attributes:
        inner_m: minimal distance between drones, metres.
        height_m: flying height above ground, metres.
        speed_mps: speed cap h_speed, metres per second.
        safety_m: minimal distance between drones and obstacles, metres.
        formation: formation code in [0, 1] (0 column ... 1 line abreast).
    """

    inner_m: float
    height_m: float
    speed_mps: float
    safety_m: float
    formation: float

    def __post_init__(self) -> None:
        for name, value in zip(BEHAVIOUR_NAMES, self.as_tuple(), strict=True):
            if not math.isfinite(value):
                raise ValueError(f"behaviour.{name} must be finite, got {value!r}")

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.inner_m, self.height_m, self.speed_mps, self.safety_m, self.formation)

    def to_array(self) -> NDArray[np.float64]:
        """The behaviour as a ``(5,)`` array in :data:`BEHAVIOUR_NAMES` order."""
        return np.array(self.as_tuple(), dtype=np.float64)

    def to_dict(self) -> dict[str, float]:
        """The behaviour keyed by :data:`BEHAVIOUR_NAMES`."""
        return dict(zip(BEHAVIOUR_NAMES, self.as_tuple(), strict=True))

    @classmethod
    def from_array(cls, values: NDArray[np.float64] | list[float]) -> Behaviour:
        """Build from a ``(5,)`` array in :data:`BEHAVIOUR_NAMES` order."""
        arr = np.asarray(values, dtype=np.float64)
        if arr.shape != (5,):
            raise ValueError(f"values must have shape (5,), got {arr.shape}")
        return cls(*(float(v) for v in arr))

    @classmethod
    def from_dict(cls, values: dict[str, float]) -> Behaviour:
        """Build from a mapping keyed by :data:`BEHAVIOUR_NAMES`."""
        missing = [n for n in BEHAVIOUR_NAMES if n not in values]
        if missing:
            raise ValueError(f"values lacks {', '.join(missing)}")
        return cls.from_array([float(values[n]) for n in BEHAVIOUR_NAMES])

    def clipped(self) -> Behaviour:
        """This behaviour clipped into :data:`BEHAVIOUR_RANGES`."""
        return Behaviour.from_array(np.clip(self.to_array(), RANGE_LOW, RANGE_HIGH))


RANGE_LOW: Final[NDArray[np.float64]] = np.array([BEHAVIOUR_RANGES[n][0] for n in BEHAVIOUR_NAMES])
RANGE_HIGH: Final[NDArray[np.float64]] = np.array([BEHAVIOUR_RANGES[n][1] for n in BEHAVIOUR_NAMES])

CONSERVATIVE: Final[Behaviour] = Behaviour(
    inner_m=BEHAVIOUR_RANGES["inner"][1],
    height_m=BEHAVIOUR_RANGES["height"][1],
    speed_mps=BEHAVIOUR_RANGES["speed"][0],
    safety_m=BEHAVIOUR_RANGES["safety"][1],
    formation=BEHAVIOUR_RANGES["formation"][0],
)
"""The safest end of every range: widest spacing, highest flight, slowest speed, largest
obstacle margin, column. No longer the fallback of an expired question (that is the
prediction, docs/method.md §4); kept as the reference of the safe end of each range."""

DEFAULT: Final[Behaviour] = Behaviour(
    inner_m=8.0, height_m=20.0, speed_mps=4.0, safety_m=5.0, formation=0.5
)
"""A moderate starting behaviour before anything has been learned."""
