"""The five preferred behaviours H of PLBA (paper §III-C, DESIGN §2.1).

A :class:`Behaviour` is what the preference model predicts, what a person
corrects and what the behaviour adjuster turns into a safe formation. The order
of :data:`BEHAVIOUR_NAMES` is the column order of every ``(n, 5)`` array in the
project (model outputs, database rows, exports).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

BEHAVIOUR_NAMES: Final[tuple[str, ...]] = ("inner", "height", "speed", "safety", "formation")
"""Column order of behaviour arrays."""

BEHAVIOUR_UNITS: Final[dict[str, str]] = {
    "inner": "m",
    "height": "m",
    "speed": "m/s",
    "safety": "m",
    "formation": "code",
}

BEHAVIOUR_MEANINGS: Final[dict[str, str]] = {
    "inner": "minimal distance between drones (coverage area)",
    "height": "flying height above ground",
    "speed": "flying-speed cap h_speed",
    "safety": "minimal distance between drones and obstacles",
    "formation": "formation code: 0 column (single file) ... 1 line abreast",
}

BEHAVIOUR_RANGES: Final[dict[str, tuple[float, float]]] = {
    "inner": (2.0, 25.0),
    "height": (5.0, 80.0),
    "speed": (0.5, 12.0),
    "safety": (1.0, 15.0),
    "formation": (0.0, 1.0),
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

    def out_of_range(self) -> list[str]:
        """Names of the behaviours outside :data:`BEHAVIOUR_RANGES`."""
        arr = self.to_array()
        return [
            n
            for n, v, lo, hi in zip(BEHAVIOUR_NAMES, arr, RANGE_LOW, RANGE_HIGH, strict=True)
            if not lo <= v <= hi
        ]


RANGE_LOW: Final[NDArray[np.float64]] = np.array([BEHAVIOUR_RANGES[n][0] for n in BEHAVIOUR_NAMES])
RANGE_HIGH: Final[NDArray[np.float64]] = np.array([BEHAVIOUR_RANGES[n][1] for n in BEHAVIOUR_NAMES])

CONSERVATIVE: Final[Behaviour] = Behaviour(
    inner_m=BEHAVIOUR_RANGES["inner"][1],
    height_m=BEHAVIOUR_RANGES["height"][1],
    speed_mps=BEHAVIOUR_RANGES["speed"][0],
    safety_m=BEHAVIOUR_RANGES["safety"][1],
    formation=BEHAVIOUR_RANGES["formation"][0],
)
"""The fallback when a query expires: the safest end of every range (DESIGN §2.4):
widest spacing, highest flight, slowest speed, largest obstacle margin, column."""

DEFAULT: Final[Behaviour] = Behaviour(
    inner_m=8.0, height_m=20.0, speed_mps=4.0, safety_m=5.0, formation=0.5
)
"""A moderate starting behaviour before anything has been learned."""
