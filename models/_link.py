"""A logit link for outputs that live in a bounded range (the behaviours do).

A model given ``output_bounds`` learns ``u = logit((y − low) / (high − low))``
instead of ``y``, and its predictions map back through the logistic function:

* the mean is ``low + span · σ(μ_u)``, the posterior median of ``y`` (σ is
  monotone), so a prediction always lies inside the range;
* the variances follow by the delta method, ``(span · σ'(μ_u))² · var_u``, so
  uncertainty shrinks towards the ends of the range where answers crowd;
* the prior variance uses the slope at the centre of the range, ``span / 4``.

Answer noise that is symmetric in the link space becomes skewed and smaller
near the bounds in the outputs' own units, which is how answers to a bounded
slider behave. An answer within :data:`MARGIN` of a bound is read as that far
inside it (at the bound ``u`` would be infinite).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

MARGIN = 0.05
"""Answers closer than this fraction of the span to a bound are read as this far inside
it. A slider pushed to its end says "at least this much", about a slider step (1–5 %
of a behaviour's span), not an extreme preference: at 0.005 an answer at a bound sat
at u = ±5.3 and dominated a link-space average of a few answers. Answer noise in the
answers' own units, clipped at the bounds (the misspecified world of
``models.research.evaluate``), then biases that average outward; at 0.05 (u = ±2.9) the
misspecified world's loss after 5 updates fell by a fifth and the logit world's
did not move (docs/decisions/answer-margin.md)."""

UNIFORM_LINK_SD = math.pi / math.sqrt(3.0)
"""Spread in the link space of an output spread uniformly over its range: the
logit of a uniform variable is standard-logistic, whose sd is π/√3."""


def check_bounds(bounds: ArrayLike) -> Array:
    """``bounds`` as a finite ``(d, 2)`` array with low < high, else ``ValueError``."""
    arr = np.asarray(bounds, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise ValueError(f"output_bounds must have shape (d, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or not np.all(arr[:, 0] < arr[:, 1]):
        raise ValueError("output_bounds must be finite with low < high in every row")
    return arr


def to_link(Y: Array, mask: NDArray[np.bool_], bounds: Array, name: str = "Y") -> Array:
    """Observed entries of ``Y (n, d)`` in the link space (masked entries 0).

    Raises ``ValueError`` naming ``name`` when an observed entry lies outside
    its bounds.
    """
    low, span = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
    if Y.shape[1] != bounds.shape[0]:
        raise ValueError(
            f"output_bounds has {bounds.shape[0]} rows but {name} has {Y.shape[1]} columns"
        )
    p = (Y - low) / span
    outside = mask & ((p < 0.0) | (p > 1.0))
    if outside.any():
        col = int(np.flatnonzero(outside.any(axis=0))[0])
        raise ValueError(
            f"{name} has values outside output_bounds in column {col} "
            f"(range {bounds[col, 0]:g} … {bounds[col, 1]:g})"
        )
    p = np.clip(p, MARGIN, 1.0 - MARGIN)
    out: Array = np.where(mask, np.log(p) - np.log1p(-p), 0.0)
    return out


def link_scale(output_scale: Array, bounds: Array) -> Array:
    """A raw-unit a-priori spread in link units (the uniform spread maps to π/√3)."""
    span = bounds[:, 1] - bounds[:, 0]
    out: Array = output_scale / (span / math.sqrt(12.0)) * UNIFORM_LINK_SD
    return out


def from_link(mean: Array, var_f: Array, var_y: Array, bounds: Array) -> tuple[Array, ...]:
    """Mean, var_f and var_y ``(n, d)`` in output units from link-space ones."""
    low, span = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
    s = 1.0 / (1.0 + np.exp(-mean))
    slope_sq = (span * s * (1.0 - s)) ** 2
    return low + span * s, slope_sq * var_f, slope_sq * var_y


def prior_from_link(prior_var: Array, bounds: Array) -> Array:
    """``(d,)`` prior variance in output units (slope at the range's centre)."""
    out: Array = ((bounds[:, 1] - bounds[:, 0]) / 4.0) ** 2 * prior_var
    return out
