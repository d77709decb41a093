"""Simulated study participants (paper §IV-B "simple" and "complex" preference).

A participant's true preference is a smooth function of the interpretable
environment descriptors of :mod:`models.environments` (clutter, openness,
water, building height, vegetation, structure): a population trend in logit
space, scaled and shifted per person, squashed into each behaviour's range.
"Complex" participants answer with input-dependent noise (larger where
cluttered); "simple" ones answer their true preference exactly. All numbers
are synthetic, not the paper's data. The console's bots (``app.bot``) use
:meth:`Participant.answer` and :meth:`Participant.rate`.

That is the **well-specified** world (``world="logit"``): its generative story
is the one PLBA assumes (smooth in the descriptors, noise symmetric in a logit
link of each range). ``Population.sample(..., world="misspecified")`` draws
:class:`MisspecifiedParticipant` instead, with the same methods, for which every
one of those assumptions is wrong:

* answer noise is added in raw behaviour units and then clipped to the ranges
  (answers pile up at the bounds), not added in logit space;
* the preference is a step function of the place: it depends only on the
  nearest archetype's scene (Euclidean in the descriptors), plus the person's
  offsets (in logit space, as in the logit world, and a raw-unit shift), so it
  is constant within a scene and jumps between scenes;
* :data:`DISSENT_SHARE` of the people (every pid with ``pid % 10`` in
  :data:`DISSENTER_DIGITS`) disagree with the pool's trend on two behaviours:
  the gain there is negated or multiplied by :data:`DISSENT_GAIN`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.base import BEHAVIOUR_NAMES, BEHAVIOUR_RANGES
from models.environments import SCENES, archetype, check_scene

Array = NDArray[np.float64]
Variant = Literal["complex", "simple"]
World = Literal["logit", "misspecified"]
WORLDS: tuple[World, ...] = ("logit", "misspecified")

DISSENTER_DIGITS: tuple[int, ...] = (1, 4, 7)
"""Misspecified world: participants whose ``pid % 10`` is one of these dissent."""
DISSENT_SHARE: float = len(DISSENTER_DIGITS) / 10.0
DISSENT_GAIN: float = 2.5
"""A dissenter's gain on a behaviour is ``-gain`` or ``DISSENT_GAIN * gain``."""
_ARCHETYPE_Z: Array = np.stack([archetype(s) for s in SCENES])

LOW: Array = np.array([BEHAVIOUR_RANGES[n][0] for n in BEHAVIOUR_NAMES])
HIGH: Array = np.array([BEHAVIOUR_RANGES[n][1] for n in BEHAVIOUR_NAMES])
RATING_KEYS: tuple[str, str, str] = ("quality", "progress", "safety")

# How much each behaviour's error matters to each rating (rows: quality,
# progress, safety; columns: inner, height, speed, safety, formation).
_RATING_WEIGHTS: Array = np.array(
    [
        [0.30, 0.50, 0.05, 0.00, 0.15],
        [0.30, 0.10, 0.45, 0.00, 0.15],
        [0.10, 0.10, 0.30, 0.50, 0.00],
    ]
)


def population_trend(z: Array) -> Array:
    """``(n, 5)`` population preference in logit space at descriptors ``z (n, 6)``.

    Open space: fast, wide, line abreast; clutter: slow, tight, single file,
    large safety margin; tall buildings: fly higher; open water: fly lower.
    The products make the map deliberately nonlinear in the descriptors.
    """
    c, o, w, h, v, s = (z[:, i] for i in range(6))
    inner = -0.4 + 1.6 * o - 1.8 * c + 0.6 * w - 1.2 * c * h
    height = -0.8 + 2.4 * h + 1.4 * v - 1.2 * w * o + 0.8 * c * s
    speed = -0.2 + 2.4 * o - 2.2 * c - 1.0 * c * s + 0.8 * w * (1.0 - c)
    safety = -0.9 + 2.4 * c + 1.2 * h - 0.8 * o + 1.0 * v * c
    formation = -0.6 + 3.0 * o - 1.6 * c + 1.2 * s * (1.0 - c) - 1.0 * v
    return np.stack([inner, height, speed, safety, formation], axis=1)


def noise_sd(z: Array) -> Array:
    """``(n,)`` answer-noise standard deviation in logit space: larger where cluttered."""
    return 0.05 + 0.6 * z[:, 0] ** 2


def raw_noise_sd(z: Array) -> Array:
    """``(n,)`` misspecified world's answer-noise sd as a fraction of each range.

    Larger where cluttered, like :func:`noise_sd`, and about the same size as the
    logit-space noise mid-range (whose raw size is ``span / 4`` times it there),
    but it does not shrink near the bounds: answers are clipped there instead.
    """
    return 0.02 + 0.15 * z[:, 0] ** 2


def nearest_archetype(z: Array) -> NDArray[np.int64]:
    """``(n,)`` index into :data:`~models.environments.SCENES` of the nearest archetype."""
    d2 = ((z[:, None, :] - _ARCHETYPE_Z[None, :, :]) ** 2).sum(-1)
    out: NDArray[np.int64] = np.argmin(d2, axis=1)
    return out


def _squash(u: Array) -> Array:
    out: Array = LOW + (HIGH - LOW) / (1.0 + np.exp(-u))
    return out


@dataclass(frozen=True)
class Participant:
    """One simulated person.

    Attributes:
        pid: index in the population.
        gain: ``(5,)`` personal sensitivity to the environment, per behaviour.
        offset: ``(5,)`` personal shift in logit space, per behaviour.
        variant: "complex" (noisy answers) or "simple" (exact answers).
    """

    pid: int
    gain: Array
    offset: Array
    variant: Variant

    def preference_at(self, z: ArrayLike) -> Array:
        """``(n, 5)`` noiseless preferred behaviour (raw units) at descriptors ``z (n, 6)``."""
        za = np.atleast_2d(np.asarray(z, dtype=np.float64))
        out: Array = _squash(self.gain * population_trend(za) + self.offset)
        return out

    def answer_at(self, z: ArrayLike, rng: np.random.Generator) -> Array:
        """``(n, 5)`` a noisy answer (raw units, inside the ranges) at descriptors ``z (n, 6)``."""
        za = np.atleast_2d(np.asarray(z, dtype=np.float64))
        u = self.gain * population_trend(za) + self.offset
        if self.variant == "complex":
            u = u + noise_sd(za)[:, None] * rng.standard_normal(u.shape)
        return _squash(u)

    def true_preference(self, scene: str) -> Array:
        """``(5,)`` noiseless preferred behaviour at ``scene``'s archetype, raw units."""
        out: Array = self.preference_at(archetype(scene))[0]
        return out

    def answer(self, scene: str, rng: np.random.Generator) -> Array:
        """``(5,)`` the behaviour asked for in ``scene`` (raw units; noisy if complex)."""
        out: Array = self.answer_at(archetype(scene), rng)[0]
        return out

    def rate(self, scene: str, flown: ArrayLike, rng: np.random.Generator) -> dict[str, int]:
        """Ratings 1-7 of task quality, progress and robot safety for a flown behaviour.

        ``flown (5,)`` raw units. Each rating falls with the weighted,
        range-normalised distance of ``flown`` from the true preference; flying
        closer to obstacles than preferred counts double for safety.
        """
        f = np.asarray(flown, dtype=np.float64)
        if f.shape != (5,) or not np.all(np.isfinite(f)):
            raise ValueError(f"flown must be a finite (5,) array, got shape {f.shape}")
        err = (f - self.true_preference(scene)) / (HIGH - LOW)
        sq = np.tile(err**2, (3, 1))
        if err[3] < 0:
            sq[2, 3] *= 4.0
        dist = np.sqrt((_RATING_WEIGHTS * sq).sum(axis=1))
        score = 1.0 + 6.0 * np.exp(-((dist / 0.2) ** 2))
        if self.variant == "complex":
            score = score + 0.4 * rng.standard_normal(3)
        ratings = np.clip(np.rint(score), 1, 7).astype(int)
        return {k: int(r) for k, r in zip(RATING_KEYS, ratings, strict=True)}


@dataclass(frozen=True)
class MisspecifiedParticipant(Participant):
    """A participant of the misspecified world (see the module docstring).

    Same methods and attributes as :class:`Participant`, plus:

    Attributes:
        raw_offset: ``(5,)`` personal shift in raw units, as a fraction of each range.
        dissenter: whether this person's trend disagrees with the pool's.
    """

    raw_offset: Array
    dissenter: bool

    def preference_at(self, z: ArrayLike) -> Array:
        """``(n, 5)`` noiseless preference: a step function of the nearest archetype."""
        za = np.atleast_2d(np.asarray(z, dtype=np.float64))
        centres = _ARCHETYPE_Z[nearest_archetype(za)]
        pref = _squash(self.gain * population_trend(centres) + self.offset)
        out: Array = np.clip(pref + self.raw_offset * (HIGH - LOW), LOW, HIGH)
        return out

    def answer_at(self, z: ArrayLike, rng: np.random.Generator) -> Array:
        """``(n, 5)`` an answer: raw-unit noise on the preference, clipped to the ranges."""
        za = np.atleast_2d(np.asarray(z, dtype=np.float64))
        pref = self.preference_at(za)
        if self.variant != "complex":
            return pref
        noise = raw_noise_sd(za)[:, None] * (HIGH - LOW) * rng.standard_normal(pref.shape)
        out: Array = np.clip(pref + noise, LOW, HIGH)
        return out


def _misspecify(p: Participant, rng: np.random.Generator) -> MisspecifiedParticipant:
    """``p`` in the misspecified world (draws from ``rng`` the same way for everyone)."""
    raw_offset = 0.05 * rng.standard_normal(5)
    flip = rng.permutation(5)[:2]
    negate = rng.random(2) < 0.5
    dissenter = p.pid % 10 in DISSENTER_DIGITS
    gain = p.gain.copy()
    if dissenter:
        gain[flip] = np.where(negate, -gain[flip], DISSENT_GAIN * gain[flip])
    return MisspecifiedParticipant(
        pid=p.pid,
        gain=gain,
        offset=p.offset,
        variant=p.variant,
        raw_offset=raw_offset,
        dissenter=bool(dissenter),
    )


@dataclass(frozen=True)
class Population(Sequence[Participant]):
    """An indexable, sized group of :class:`Participant`."""

    participants: tuple[Participant, ...]

    @classmethod
    def sample(
        cls,
        size: int = 20,
        seed: int = 0,
        variant: Variant = "complex",
        world: World = "logit",
    ) -> Population:
        """``size`` participants drawn with ``seed``; ``variant`` "complex" or "simple".

        ``world`` "logit" (the default, :class:`Participant`) or "misspecified"
        (:class:`MisspecifiedParticipant`: the same people's gains and offsets,
        drawn identically, plus a raw-unit offset and the dissenters' gains).
        """
        if size < 1:
            raise ValueError(f"size must be positive, got {size}")
        if variant not in ("complex", "simple"):
            raise ValueError(f"variant must be 'complex' or 'simple', got {variant!r}")
        if world not in WORLDS:
            raise ValueError(f"world must be 'logit' or 'misspecified', got {world!r}")
        rng = np.random.default_rng(seed)
        people: tuple[Participant, ...] = tuple(
            Participant(
                pid=i,
                gain=np.clip(1.0 + 0.15 * rng.standard_normal(5), 0.6, 1.4),
                offset=0.35 * rng.standard_normal(5),
                variant=variant,
            )
            for i in range(size)
        )
        if world == "misspecified":
            extra = np.random.default_rng([seed, 1])
            people = tuple(_misspecify(p, extra) for p in people)
        return cls(people)

    def __len__(self) -> int:
        return len(self.participants)

    def __getitem__(self, index: int) -> Participant:  # type: ignore[override]
        return self.participants[index]

    def __iter__(self) -> Iterator[Participant]:
        return iter(self.participants)


def archetype_table(
    population: Population, rng: np.random.Generator, *, draws: int = 50
) -> dict[str, dict[str, tuple[float, float]]]:
    """Per scene and behaviour, (mean, variance) of the population's answers (synthetic)."""
    table: dict[str, dict[str, tuple[float, float]]] = {}
    for scene in SCENES:
        check_scene(scene)
        answers = np.stack([p.answer(scene, rng) for p in population for _ in range(draws)])
        table[scene] = {
            name: (float(answers[:, j].mean()), float(answers[:, j].var()))
            for j, name in enumerate(BEHAVIOUR_NAMES)
        }
    return table
