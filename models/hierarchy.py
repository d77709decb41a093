"""Population model plus a per-participant effect, for the live study.

Use it when one model serves a study's participants one after another (or at
once) and each of them should get their own behaviour within a few answers:

    u_p(x) = f(x) + δ_p(x),   y = low + span · σ(u_p(x) + ε)

in the logit link space of the behaviours (:mod:`models._link`). ``f`` is the
population preference, shared by everyone; ``δ_p`` is participant ``p``'s own
deviation, a Gaussian process with a constant part (a person who likes
everything a bit higher) and a smooth part over the place descriptors (a person
who likes the park more open than the pool does). A person's own answers move
``δ_p``, and so their own predictions, at once; the population learns them when
their session ends (:meth:`HierarchicalPreference.end_person`), so a person's
answers are never counted twice.

The population ``f`` is an exact GP with **fixed, sane hyperparameters** while
the data cannot support learning them (fewer than ``learn_after_rows``
answers): with no data at all it predicts the prior behaviour (the console's
``DEFAULT``) with the prior spread. From ``learn_after_rows`` answers on, a
model that learns its hyperparameters takes over (:class:`~models.PreferenceGP`
in the ``plba`` condition, ridge in ``linear``); it is updated online from then
on. ``δ_p`` keeps fixed hyperparameters: a dozen answers per person cannot
support more.

Uncertainty is reported on one scale for every model (:func:`uncertainty`): the
epistemic sd of a behaviour in the link space over the link-space sd of a
preference spread uniformly over its range (π/√3): about 1 for the prior, 0 for
certainty, capped at √3. Read in the link space it never mixes the slope of the
link at the mean with the slope elsewhere, and every answer can only lower it
(in output units an answer that moves a prediction from the edge of the range
to its middle would raise the spread).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit

from models import _link
from models._arrays import as_matrix
from models._onepoint import (
    FixedPoint,
    KernelTerms,
    PersonPoint,
    PersonState,
    PopulationPoint,
    SharedRowPersonPoint,
    person_point,
)
from models._predictor_cache import CachedPredictor

Array = NDArray[np.float64]
_JITTER = 1e-8
MAX_SCALE = math.sqrt(3.0)
"""The cap of the uncertainty scale (a spread beyond the whole range)."""


class LinkModel(Protocol):
    """A population model that learns its hyperparameters (fit, update, link-space
    predictions): :class:`~models.PreferenceGP` or :class:`~models.LinearPreference`
    built with ``output_bounds``."""

    def fit(self, X: Array, Y: Array) -> None: ...
    def update(self, X_new: Array, Y_new: Array) -> None: ...
    def predict_link(self, X: ArrayLike) -> tuple[Array, Array, Array]: ...


@dataclass(frozen=True)
class KernelSpec:
    """Fixed hyperparameters of an exact GP in the link space (all variances in link
    units squared; inputs are standardised place descriptors).

    Attributes:
        constant_var: variance of a constant offset.
        se_var: variance of the squared-exponential part.
        lengthscale: SE lengthscale, standardised descriptor units.
        linear_var: variance of a Bayesian linear part, per unit-variance descriptor
            divided by the number of descriptors (0: none).
        noise_var: observation noise variance.
    """

    constant_var: float
    se_var: float
    lengthscale: float
    noise_var: float
    linear_var: float = 0.0

    def __post_init__(self) -> None:
        for name in ("constant_var", "se_var", "linear_var"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        for name in ("lengthscale", "noise_var"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and positive, got {value!r}")

    @property
    def terms(self) -> KernelTerms:
        """The numbers the one-point paths use (:mod:`models._onepoint`)."""
        return KernelTerms(
            self.constant_var, self.se_var, 1.0 / self.lengthscale**2, self.linear_var
        )

    @property
    def prior_var(self) -> float:
        """Prior variance at a point with ``‖x‖² = D`` (a typical standardised point)."""
        return self.constant_var + self.se_var + self.linear_var

    def __call__(self, A: Array, B: Array) -> Array:
        """``(n, m)`` kernel matrix between ``A (n, D)`` and ``B (m, D)``."""
        sq = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * A @ B.T
        out = self.constant_var + self.se_var * np.exp(
            -0.5 * np.maximum(sq, 0.0) / self.lengthscale**2
        )
        if self.linear_var > 0.0:
            out = out + self.linear_var * (A @ B.T) / A.shape[1]
        result: Array = out
        return result

    def diag(self, A: Array) -> Array:
        """``(n,)`` prior variance at each row of ``A (n, D)``."""
        out = np.full(A.shape[0], self.constant_var + self.se_var)
        if self.linear_var > 0.0:
            out = out + self.linear_var * (A * A).sum(1) / A.shape[1]
        result: Array = out
        return result


POPULATION_PRIOR = KernelSpec(
    constant_var=1.0, se_var=1.5, lengthscale=3.0, noise_var=0.5, linear_var=0.0
)
"""The population GP before it learns (link units): a prior spread of √2.5 ≈ 1.6
around the prior behaviour (the spread of a uniform preference is π/√3 ≈ 1.8),
places of one scene type correlated (lengthscale 3 over descriptors whose scene
indicators alone put two scene types about 4 apart), and the noise of pooled
answers: a person's own deviation plus their answer noise (``PERSON_PRIOR``)."""
POPULATION_PRIOR_LINEAR = KernelSpec(
    constant_var=1.0, se_var=0.0, lengthscale=1.0, noise_var=0.5, linear_var=1.5
)
"""The ``linear`` condition's fixed-hyperparameter stage: Bayesian linear regression
with the same prior spread and noise as :data:`POPULATION_PRIOR`."""
PERSON_PRIOR = KernelSpec(constant_var=0.25, se_var=0.05, lengthscale=3.0, noise_var=0.1)
"""A person's deviation from the pool (link units): an offset of sd 0.5, a per-scene
part of sd 0.22, and answer noise of sd 0.3 (a per-scene part of sd 0.4 fitted a few
answers' noise as bumps inside the scene: docs/decisions/answer-margin.md)."""


class FixedGP:
    """Exact GP regression per output with shared fixed hyperparameters.

    Args:
        kernel: the hyperparameters.
        prior_mean: ``(d,)`` constant prior mean, link units.
    """

    def __init__(self, kernel: KernelSpec, prior_mean: ArrayLike) -> None:
        self.kernel = kernel
        self.prior_mean = np.asarray(prior_mean, dtype=np.float64)
        self._X: Array = np.zeros((0, 0))
        self._alpha: Array = np.zeros((0, self.prior_mean.size))
        self._inv: Array = np.zeros((0, 0))
        self._point: FixedPoint | None = None

    @property
    def num_data(self) -> int:
        return int(self._X.shape[0])

    def fit(self, X: Array, U: Array) -> None:
        """Condition on ``X (n, D)`` and link-space targets ``U (n, d)`` (n may be 0)."""
        self._point = None
        if X.shape[0] == 0:
            self._X, self._alpha = X, np.zeros((0, self.prior_mean.size))
            self._inv = np.zeros((0, 0))
            return
        gram = self.kernel(X, X) + (self.kernel.noise_var + _JITTER) * np.eye(X.shape[0])
        inv = np.asarray(np.linalg.inv(gram), dtype=np.float64)
        self._X, self._inv = X, inv
        self._alpha = inv @ (U - self.prior_mean)

    def predict_link(self, X: ArrayLike) -> tuple[Array, Array, Array]:
        """Mean, var_f, var_y ``(n, d)`` in link units at ``X (n, D)``."""
        Xa = np.asarray(X, dtype=np.float64)
        prior = self.kernel.diag(Xa)
        d = self.prior_mean.size
        if self.num_data == 0:
            mean = np.tile(self.prior_mean, (Xa.shape[0], 1))
            var = np.tile(prior[:, None], (1, d))
        else:
            k = self.kernel(Xa, self._X)
            mean = self.prior_mean + k @ self._alpha
            reduce = np.einsum("nm,mk,nk->n", k, self._inv, k)
            var = np.tile(np.maximum(prior - reduce, 1e-12)[:, None], (1, d))
        return mean, var, var + self.kernel.noise_var

    def predict_one(self, x: Array) -> tuple[Array, Array, Array]:
        """:meth:`predict_link` at one point ``x (D,)``: mean, var_f, var_y ``(d,)``."""
        if self.num_data == 0:
            var = np.full(self.prior_mean.size, self.kernel.diag(x[None, :])[0])
            return self.prior_mean.copy(), var, var + self.kernel.noise_var
        point = self._point
        if point is None:
            point = self._point = FixedPoint(
                X=self._X,
                x_sq=(self._X * self._X).sum(1),
                kernel=self.kernel.terms,
                inv_alpha=np.ascontiguousarray(np.c_[self._inv, self._alpha]),
                prior_mean=self.prior_mean,
                noise_var=self.kernel.noise_var,
            )
        return point(x)


class PersonEffect:
    """One participant's posterior: the population's posterior plus their deviation
    δ_p, conditioned jointly on their own answers (exact, per output).

    The population's posterior enters as the prior of ``f``: its mean ``m`` and a
    covariance ``C(a, b) ≈ r(a, b) √(v(a) v(b))`` built from its epistemic variance
    ``v`` and the correlation ``r`` of the population's prior kernel (the learned
    population model exposes variances, not cross-covariances). So where the pool
    knows nothing a person's answers move their own prediction almost all the way;
    where it knows a lot they move mostly ``δ_p``.
    """

    def __init__(self, kernel: KernelSpec, correlation: KernelSpec, num_outputs: int) -> None:
        self.kernel = kernel
        self.correlation = correlation
        self.d = num_outputs
        self.X: Array = np.zeros((0, 0))
        self.U: Array = np.zeros((0, num_outputs))
        self._alpha: Array = np.zeros((num_outputs, 0))
        self._inv: Array = np.zeros((num_outputs, 0, 0))
        self._sd: Array = np.zeros((0, num_outputs))
        self._point: PersonPoint | SharedRowPersonPoint | None = None

    @property
    def num_data(self) -> int:
        return int(self.U.shape[0])

    def add(self, x: Array, u: Array) -> None:
        """Record an answer: descriptors ``x (D,)``, link-space answer ``u (d,)``."""
        self.X = x[None, :].copy() if self.num_data == 0 else np.vstack([self.X, x[None, :]])
        self.U = np.vstack([self.U, u[None, :]])

    def _corr(self, A: Array, B: Array) -> Array:
        k = self.correlation(A, B)
        out: Array = k / np.sqrt(np.outer(self.correlation.diag(A), self.correlation.diag(B)))
        return out

    def condition(self, pop_mean: Array, pop_var: Array) -> None:
        """Refresh the posterior against the population's mean and epistemic variance
        ``(n, d)`` at this person's answers (call after :meth:`add` or a population change)."""
        n = self.num_data
        if n == 0:
            return
        base = self.kernel(self.X, self.X)
        corr = self._corr(self.X, self.X)
        sd = np.sqrt(np.maximum(pop_var, 0.0))
        resid = self.U - pop_mean
        inv = np.empty((self.d, n, n))
        alpha = np.empty((self.d, n))
        eye = np.eye(n) * (self.kernel.noise_var + _JITTER)
        for i in range(self.d):
            gram = base + corr * np.outer(sd[:, i], sd[:, i]) + eye
            inv[i] = np.linalg.inv(gram)
            alpha[i] = inv[i] @ resid[:, i]
        self._inv, self._alpha, self._sd = inv, alpha, sd
        self._point = None

    def predict(self, X: Array, pop_var: Array) -> tuple[Array, Array]:
        """Shift of the mean from the population's, and the total epistemic variance
        (population plus δ_p), ``(n, d)`` in link units at ``X (n, D)`` where the
        population's epistemic variance is ``pop_var (n, d)``."""
        prior = self.kernel.diag(X)[:, None] + pop_var
        if self.num_data == 0:
            return np.zeros((X.shape[0], self.d)), prior
        k = self.kernel(X, self.X)  # (n, m)
        corr = self._corr(X, self.X)
        sd = np.sqrt(np.maximum(pop_var, 0.0))  # (n, d)
        # cross-covariance per output: (d, n, m)
        cross = k[None] + corr[None] * sd.T[:, :, None] * self._sd.T[:, None, :]
        mean = np.einsum("inm,im->ni", cross, self._alpha)
        reduce = np.einsum("inm,imk,ink->ni", cross, self._inv, cross)
        return mean, np.maximum(prior - reduce, 1e-12)

    def predict_one(self, x: Array, pop_var: Array) -> tuple[Array, Array]:
        """:meth:`predict` at one point ``x (D,)`` with the population's epistemic
        variance ``pop_var (d,)`` there: mean shift and variance ``(d,)``."""
        if self.num_data == 0 or self._alpha.shape[1] != self.num_data:
            mean, var = self.predict(x[None, :], pop_var[None, :])
            return mean[0], var[0]
        point = self._point
        if point is None:
            point = self._point = person_point(
                PersonState(
                    X=self.X,
                    kernel=self.kernel.terms,
                    correlation=self.correlation.terms,
                    corr_diag=self.correlation.diag(self.X),
                    sd=self._sd,
                    inv=self._inv,
                    alpha=self._alpha,
                )
            )
        return point(x, pop_var)


def uncertainty(var: Array) -> Array:
    """Link-space epistemic variance ``var`` on the one uncertainty scale: its sd over
    the sd of a uniform preference, capped at √3 (see the module docstring)."""
    out: Array = np.minimum(np.sqrt(np.maximum(var, 0.0)) / _link.UNIFORM_LINK_SD, MAX_SCALE)
    return out


def _sigmoid(u: Array) -> Array:
    out: Array = 1.0 / (1.0 + np.exp(-np.clip(u, -50.0, 50.0)))
    return out


@dataclass(frozen=True)
class PersonalPrediction:
    """Predictions for one participant at ``n`` places, ``d`` behaviours.

    Attributes:
        mean: ``(n, d)`` predicted behaviour, output units (the posterior median).
        var_f: ``(n, d)`` epistemic variance, output units squared (delta method).
        uncertainty: ``(n, d)`` the one uncertainty scale (:func:`uncertainty`, 0 … √3).
        var_y: ``(n, d)`` predictive variance of an answer, output units squared.
    """

    mean: Array
    var_f: Array
    uncertainty: Array
    var_y: Array


class HierarchicalPreference:
    """Population model plus participant effects; see the module docstring.

    Args:
        bounds: ``(d, 2)`` low and high of each behaviour.
        prior_mean: ``(d,)`` the prior behaviour, output units (inside the bounds).
        population_prior: fixed hyperparameters of the population before it learns.
        person_prior: fixed hyperparameters of every participant's deviation.
        make_learned: builds the population model that learns its hyperparameters
            (``None``: the fixed-hyperparameter GP throughout).
        learn_after_rows: population answers from which ``make_learned`` takes over.
        input_weights: ``(D,)`` fixed relevance of each input, multiplied into it before
            any kernel sees it (the fixed kernels' ARD; ``None``: all 1).
        deviations: ``(column, typical column)`` pairs: the model sees ``column`` minus
            ``typical column`` in place of ``column`` (a place descriptor as its
            deviation from its scene's typical value, the typical value beside it), so
            that what varies between scenes and what varies inside one are separate
            inputs. Applied before ``input_weights``.
    """

    def __init__(
        self,
        *,
        bounds: ArrayLike,
        prior_mean: ArrayLike,
        population_prior: KernelSpec = POPULATION_PRIOR,
        person_prior: KernelSpec = PERSON_PRIOR,
        make_learned: Callable[[], LinkModel] | None = None,
        learn_after_rows: int = 40,
        input_weights: ArrayLike | None = None,
        deviations: Sequence[tuple[int, int]] = (),
    ) -> None:
        self.bounds = _link.check_bounds(bounds)
        pairs = [(int(a), int(b)) for a, b in deviations]
        if any(a < 0 or b < 0 or a == b for a, b in pairs):
            raise ValueError(f"deviations must pair two different columns, got {deviations!r}")
        self._dev_cols = np.array([a for a, _ in pairs], dtype=np.intp)
        self._dev_refs = np.array([b for _, b in pairs], dtype=np.intp)
        self._weights = (
            None
            if input_weights is None
            else as_matrix(
                np.atleast_2d(np.asarray(input_weights, dtype=np.float64)), "input_weights"
            )[0]
        )
        self._dev_top = int(max(self._dev_cols.max(), self._dev_refs.max())) if pairs else -1
        if self._weights is not None and self._dev_top >= self._weights.shape[0]:
            raise ValueError(
                f"deviations name column {self._dev_top}, input_weights has "
                f"{self._weights.shape[0]}"
            )
        # a deviation's weight, for the one-point path's (x − x_ref) · w = x·w − x_ref·w
        self._dev_scale = (
            np.ones(len(pairs)) if self._weights is None else self._weights[self._dev_cols]
        )
        mean = np.asarray(prior_mean, dtype=np.float64)
        d = self.bounds.shape[0]
        if mean.shape != (d,):
            raise ValueError(f"prior_mean must have shape ({d},), got {mean.shape}")
        if learn_after_rows < 2:
            raise ValueError(f"learn_after_rows must be at least 2, got {learn_after_rows}")
        self._prior_link = _link.to_link(mean[None, :], np.ones((1, d), bool), self.bounds)[0]
        self.population_prior = population_prior
        self.person_prior = person_prior
        self._make_learned = make_learned
        self.learn_after_rows = int(learn_after_rows)
        self._lock = threading.RLock()
        self._pop_X: list[Array] = []
        self._pop_Y: list[Array] = []
        self._fixed = FixedGP(population_prior, self._prior_link)
        self._learned: LinkModel | None = None
        self._persons: dict[str, PersonEffect] = {}
        self._pop_point: PopulationPoint | None = None
        self._low = self.bounds[:, 0].copy()
        self._span = self.bounds[:, 1] - self.bounds[:, 0]
        self._person_terms = person_prior.terms

    # -------------------------------------------------------------- state
    @property
    def num_population(self) -> int:
        """Answers the population has learned."""
        return len(self._pop_X)

    @property
    def learned(self) -> LinkModel | None:
        """The population model that learns its hyperparameters, once it has taken over."""
        return self._learned

    def population_inputs(self, X: ArrayLike) -> Array:
        """``X (n, D)`` descriptors as the population model sees them (deviations from
        the typical values, then scaled by the input weights): what a model for
        :meth:`replace_learned` is trained on."""
        return self._inputs(as_matrix(X, "X"))

    def replace_learned(self, model: LinkModel) -> None:
        """Swap in a refitted population model, trained on the same population answers
        at :meth:`population_inputs` (the model is queried and updated there)."""
        with self._lock:
            self._learned = model
            self._recondition_all()

    @property
    def learns_hyperparameters(self) -> bool:
        """Whether the population model now learns its hyperparameters."""
        return self._learned is not None

    def person_answers(self, person: str) -> int:
        effect = self._persons.get(person)
        return 0 if effect is None else effect.num_data

    @property
    def num_outputs(self) -> int:
        return int(self.bounds.shape[0])

    def _inputs(self, X: Array) -> Array:
        if self._dev_top >= 0:
            top = self._dev_top
            if X.shape[1] <= top:
                raise ValueError(f"X has {X.shape[1]} columns but deviations name column {top}")
            X = X.copy()
            X[:, self._dev_cols] -= X[:, self._dev_refs]
        w = self._weights
        if w is None:
            return X
        if X.shape[1] != w.shape[0]:
            raise ValueError(f"X has {X.shape[1]} columns but input_weights {w.shape[0]}")
        out: Array = X * w
        return out

    def _input_one(self, row: Array) -> Array | None:
        """:meth:`_inputs` of one row ``(D,)`` without its checks and copies (the
        console's call, once per decision); ``None`` when the row's width does not fit."""
        w = self._weights
        if w is None:
            x = row.copy()
        elif row.shape[0] != w.shape[0]:
            return None
        else:
            x = row * w
        if self._dev_top >= 0:
            if row.shape[0] <= self._dev_top:
                return None
            x[self._dev_cols] -= row[self._dev_refs] * self._dev_scale
        return x

    def _link(self, Y: Array, name: str) -> Array:
        return _link.to_link(Y, np.ones(Y.shape, bool), self.bounds, name)

    # ----------------------------------------------------------- learning
    def add_population(self, X: ArrayLike, Y: ArrayLike) -> None:
        """Teach the population ``X (k, D)`` descriptors and ``Y (k, d)`` answers (output
        units). Below ``learn_after_rows`` the fixed-hyperparameter GP is conditioned on
        all of them; from there on the learned model is fitted once and then updated."""
        Xa = self._inputs(as_matrix(X, "X"))
        Ya = as_matrix(Y, "Y", cols=self.num_outputs)
        if Xa.shape[0] != Ya.shape[0]:
            raise ValueError(f"X has {Xa.shape[0]} rows but Y has {Ya.shape[0]}")
        self._link(Ya, "Y")  # bounds checked before anything is kept
        self._teach(Xa, Ya)

    def _teach(self, Xa: Array, Ya: Array) -> None:
        """Add weighted inputs ``Xa`` and answers ``Ya`` to the population."""
        with self._lock:
            self._pop_X.extend(Xa)
            self._pop_Y.extend(Ya)
            X_all, Y_all = np.stack(self._pop_X), np.stack(self._pop_Y)
            if self._learned is not None:
                self._learned.update(Xa, Ya)
            elif self._make_learned is not None and len(X_all) >= self.learn_after_rows:
                learned = self._make_learned()
                learned.fit(X_all, Y_all)
                self._learned = learned
            else:
                self._fixed.fit(X_all, self._link(Y_all, "Y"))
            self._recondition_all()

    def add_answer(self, person: str, x: ArrayLike, y: ArrayLike) -> None:
        """Record participant ``person``'s answer ``y (d,)`` (output units) at ``x (D,)``."""
        xa = self._inputs(as_matrix(np.atleast_2d(np.asarray(x, dtype=np.float64)), "x"))[0]
        ya = as_matrix(np.atleast_2d(np.asarray(y, dtype=np.float64)), "y", cols=self.num_outputs)
        u = self._link(ya, "y")[0]
        with self._lock:
            effect = self._persons.setdefault(person, self._new_effect())
            effect.add(xa, u)
            self._recondition(effect)

    def end_person(self, person: str) -> int:
        """Move ``person``'s answers into the population; returns how many."""
        with self._lock:
            effect = self._persons.pop(person, None)
            if effect is None or effect.num_data == 0:
                return 0
            Y = self.bounds[:, 0] + (self.bounds[:, 1] - self.bounds[:, 0]) * _sigmoid(effect.U)
            self._teach(effect.X, Y)
            return effect.num_data

    def drop_person(self, person: str) -> None:
        """Forget ``person``'s effect without teaching the population (withdrawal)."""
        with self._lock:
            self._persons.pop(person, None)

    def _population_link(self, X: Array) -> tuple[Array, Array, Array]:
        learned = self._learned
        if learned is not None:
            return learned.predict_link(X)
        return self._fixed.predict_link(X)

    def _new_effect(self) -> PersonEffect:
        return PersonEffect(self.person_prior, self.population_prior, self.num_outputs)

    def _recondition(self, effect: PersonEffect) -> None:
        mean, var_f, _ = self._population_link(effect.X)
        effect.condition(mean, var_f)

    def _recondition_all(self) -> None:
        for effect in self._persons.values():
            self._recondition(effect)

    # --------------------------------------------------------- prediction
    def predict(self, X: ArrayLike, person: str | None = None) -> PersonalPrediction:
        """Predictions at ``X (n, D)`` for ``person`` (``None``: a new participant).

        One point (the console's call, once per decision) takes the lean path of
        :mod:`models._onepoint`, which gives the same numbers to rounding.
        """
        if type(X) is np.ndarray and X.dtype == np.float64 and X.ndim == 2 and X.shape[0] == 1:
            x = self._input_one(X[0])
            if x is not None and math.isfinite(x @ x):  # else the general path names it
                return self._predict_one(x, person)
        Xa = self._inputs(as_matrix(X, "X"))
        if Xa.shape[0] == 1:
            return self._predict_one(Xa[0], person)
        return self._predict_general(Xa, person)

    def _predict_general(self, Xa: Array, person: str | None) -> PersonalPrediction:
        """:meth:`predict` at weighted inputs ``Xa (n, D)``, the straightforward way."""
        with self._lock:
            effect = self._persons.get(person) if person is not None else None
            mean, var_f, var_y = self._population_link(Xa)
            d_mean, epistemic = (effect or self._new_effect()).predict(Xa, var_f)
            learned = self._learned is not None
        mu = mean + d_mean
        noise = np.maximum(var_y - var_f, 0.0)
        if learned:
            # a learned population's noise pools everyone's deviations; a known
            # person's answers scatter by their own answer noise only
            noise = np.minimum(noise, self.person_prior.noise_var)
        else:
            noise = np.full_like(noise, self.person_prior.noise_var)
        p = _sigmoid(mu)
        slope_sq = (self._span * p * (1.0 - p)) ** 2  # the delta method, for reporting only
        return PersonalPrediction(
            mean=self._low + self._span * p,
            var_f=slope_sq * epistemic,
            uncertainty=uncertainty(epistemic),
            var_y=slope_sq * (epistemic + noise),
        )

    def _predict_one(self, x: Array, person: str | None) -> PersonalPrediction:
        """:meth:`predict` at one (weighted) point ``x (D,)``, the same steps on ``(d,)``
        arrays through :mod:`models._onepoint`."""
        with self._lock:
            effect = self._persons.get(person) if person is not None else None
            mu, var_f, pop_noise = self._population_one(x)
            if effect is None:
                terms = self._person_terms
                xx = float(x @ x) if terms.linear_var > 0.0 else 0.0
                epistemic = var_f + terms.diag(xx, x.shape[0])
            else:
                d_mean, epistemic = effect.predict_one(x, var_f)
                mu = mu + d_mean
        noise: Array | float = self.person_prior.noise_var
        if pop_noise is not None:  # a learned population (see _predict_general)
            noise = np.minimum(pop_noise, noise)
        p = expit(mu)  # _sigmoid's values without its clip (|u| > 50 is 0 or 1 either way)
        span_p = self._span * p
        slope_sq = span_p * (1.0 - p)
        slope_sq *= slope_sq
        var_y = epistemic + noise
        var_y *= slope_sq
        # uncertainty(epistemic): epistemic > 0 here (a person's is clamped at 1e-12, a
        # newcomer's is the population's var_f >= 0 plus the person prior's variance)
        scaled = np.sqrt(epistemic)
        scaled *= 1.0 / _link.UNIFORM_LINK_SD
        return PersonalPrediction(
            mean=(span_p + self._low)[None, :],
            var_f=(slope_sq * epistemic)[None, :],
            uncertainty=np.minimum(scaled, MAX_SCALE, out=scaled)[None, :],
            var_y=var_y[None, :],
        )

    def _population_one(self, x: Array) -> tuple[Array, Array, Array | None]:
        """The population's link-space mean, var_f and noise variance (``var_y −
        var_f``, ``None`` before the population learns) ``(d,)`` at one point ``x (D,)``."""
        learned = self._learned
        if learned is None:
            mean, var_f, _ = self._fixed.predict_one(x)
            return mean, var_f, None
        cache = getattr(learned, "_cache", None)  # PreferenceGP's cached predictor
        if not isinstance(cache, CachedPredictor):
            mean, var_f, var_y = learned.predict_link(x[None, :])
            return mean[0], var_f[0], np.maximum(var_y[0] - var_f[0], 0.0)
        point = self._pop_point
        if point is None or point.source is not cache:
            point = self._pop_point = PopulationPoint.of(cache)
        if x.shape[0] != cache.x_mean.shape[0]:
            raise ValueError(f"X must have {cache.x_mean.shape[0]} columns, got {x.shape[0]}")
        return point(x)
