"""One-point prediction of :class:`~models.hierarchy.HierarchicalPreference`, lean.

The console asks the live study's model for one place per decision per
session. The general ``(n, D)`` code paths cost a few dozen small numpy calls
each (population, participant effect, output mapping), about 0.1 ms for one
point, most of it per-call overhead. The classes here fold everything that
does not depend on the query point into arrays once per model state (rebuilt
when the state changes), so one point costs a handful of small matrix
products: :class:`PopulationPoint` for the learned population GP (its cost is
then mostly reading its ``(L, M, M)`` variance matrices), :class:`FixedPoint`
for the fixed-hyperparameter one, and :func:`person_point` for a participant
effect (:class:`SharedRowPersonPoint` when the person's kernel and the
population's correlation are a constant plus one SE of one lengthscale, as the
console's are: the whole effect is then a polynomial in one kernel row;
:class:`PersonPoint` otherwise). The results equal the general paths' to
rounding (tests compare them to 1e-9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models._predictor_cache import CachedPredictor

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PopulationPoint:
    """:meth:`models._predictor_cache.CachedPredictor.predict` for one point.

    Built by :meth:`of`; ``source`` is the predictor it was built from (a model
    swaps in a new predictor whenever it changes, so identity tells staleness).
    With ``s_l`` the outputscale, the SE part of the kernel row is
    ``s_l · exp(−½ (‖x‖² + ‖z‖² − 2 xᵀz))``; ``s_l`` is folded into the cached
    matrices (``k = s_l k̃`` gives ``kᵀBk = k̃ᵀ(s_l² B)k̃`` and ``kᵀa = k̃ᵀ(s_l a)``),
    and the linear kernel's variance over ``s_l`` into its cross terms, so the row
    costs an exponential and one addition. The general path clamps the squared
    distance at 0 before the exponential; here the clamp is left out, as it only
    catches rounding (of order 1e-15 in the exponent, a relative 1e-15 in the row).
    """

    source: CachedPredictor
    proj: Array  # (D, L·M [+ L·M] + 2d): SE cross terms, scaled linear ones, then out_proj
    bias: Array  # added to ``xc @ proj``: −½‖z‖² (SE), 0 (linear), out_bias, log_noise0
    half_sq_proj: Array  # (D, L [+ L]): −½ of sq_proj's SE columns [, its linear one × lin_var]
    noise_lo: Array  # (d,) the noise clamp, shifted by log_noise0
    noise_hi: Array
    ba: Array  # (L, M, M + 1): [s² B | s a]
    num_inducing: int
    linear: bool

    @classmethod
    def of(cls, c: CachedPredictor) -> PopulationPoint:
        num_latents, num_inducing = c.b.shape[0], c.b.shape[1]
        width = c.proj.shape[2]
        num_features = c.proj.shape[1]
        scale = c.outputscale[:, :, 0]  # (L, 1)
        # columns: every latent's SE cross terms, then every latent's linear ones times
        # its linear variance over its outputscale (each block contiguous), then out_proj
        blocks = [c.proj[:, :, :num_inducing].transpose(1, 0, 2)]
        if width > num_inducing:
            ratio = (c.lin_var[:, None] / scale)[None, :, :]  # (1, L, 1)
            blocks.append(c.proj[:, :, num_inducing:].transpose(1, 0, 2) * ratio)
        proj = np.concatenate([b.reshape(num_features, -1) for b in blocks] + [c.out_proj], axis=1)
        half = -0.5 * c.sq_proj[:, :num_latents]
        if width > num_inducing:  # ‖x_std‖² times each latent's linear variance
            half = np.c_[half, c.sq_proj[:, num_latents:] * c.lin_var[None, :]]
        bias = np.zeros(proj.shape[1])
        bias[: num_latents * num_inducing] = -0.5 * c.z_sq[:, 0, :].ravel()
        d = c.out_bias.shape[0]
        bias[-2 * d :] = np.concatenate([c.out_bias, c.log_noise0])
        return cls(
            source=c,
            proj=np.ascontiguousarray(proj),
            bias=bias,
            half_sq_proj=np.ascontiguousarray(half),
            noise_lo=c.noise_lo + c.log_noise0,
            noise_hi=c.noise_hi + c.log_noise0,
            ba=np.ascontiguousarray(
                np.concatenate([c.b * scale[:, :, None] ** 2, c.a * scale[:, :, None]], axis=2)
            ),
            num_inducing=num_inducing,
            linear=width > num_inducing,
        )

    def __call__(self, x: Array) -> tuple[Array, Array, Array]:
        """Mean, var_f and the noise variance (``var_y − var_f``) ``(d,)`` at raw
        inputs ``x (D,)``."""
        c = self.source
        m, d = self.num_inducing, c.out_bias.shape[0]
        num_latents = c.k_xx0.shape[0]
        size = num_latents * m
        xc = x - c.x_mean
        t = xc @ self.proj
        t += self.bias
        # −½‖x_l‖² per latent, then the linear kernel's prior variance per latent
        half_norms = (xc * xc) @ self.half_sq_proj
        e = t[:size].reshape(num_latents, m)
        e += half_norms[:num_latents, None]
        k = np.exp(e, out=e)  # the kernel row over the outputscale
        if self.linear:
            k += t[size : 2 * size].reshape(num_latents, m)
        kb = np.matmul(k[:, None, :], self.ba)  # (L, 1, M + 1)
        g_var = np.matmul(kb[:, :, :m], k[:, :, None])[:, 0, 0]
        g_var += c.k_xx0
        if self.linear:
            g_var += half_norms[num_latents:]
        mean = t[-2 * d : -d]
        mean += kb[:, 0, m] @ c.mix_mean
        var_f = np.maximum(g_var, 0.0, out=g_var) @ c.mix_var
        log_noise = np.minimum(np.maximum(t[-d:], self.noise_lo), self.noise_hi)
        return mean, var_f, np.exp(log_noise, out=log_noise)


@dataclass(frozen=True)
class KernelTerms:
    """A :class:`~models.hierarchy.KernelSpec`'s numbers for :class:`PersonPoint`."""

    constant_var: float
    se_var: float
    inv_ls_sq: float
    linear_var: float

    def diag(self, x_sq: float, num_inputs: int) -> float:
        out = self.constant_var + self.se_var
        if self.linear_var > 0.0:
            out += self.linear_var * x_sq / num_inputs
        return out

    def row(self, half_sq: Array, dot: Array, num_inputs: int) -> Array:
        """``(m,)`` the kernel between a point and the person's answers, from
        ``half_sq`` = −½ max(squared distance, 0) and ``dot`` = the inner products."""
        out: Array = self.constant_var + self.se_var * np.exp(half_sq * self.inv_ls_sq)
        if self.linear_var > 0.0:
            out = out + self.linear_var * dot / num_inputs
        return out


@dataclass(frozen=True)
class PersonState:
    """A conditioned participant effect, as the one-point predictors read it.

    Attributes:
        X: ``(m, D)`` the person's (weighted) inputs.
        kernel, correlation: the person's kernel and the population's correlation.
        corr_diag: ``(m,)`` the correlation kernel's prior variance at ``X``.
        sd: ``(m, d)`` the population's epistemic sd at ``X``.
        inv: ``(d, m, m)`` the inverse Gram per output; ``alpha``: ``(d, m)``.
    """

    X: Array
    kernel: KernelTerms
    correlation: KernelTerms
    corr_diag: Array
    sd: Array
    inv: Array
    alpha: Array


def person_point(state: PersonState) -> PersonPoint | SharedRowPersonPoint:
    """The one-point predictor of a conditioned participant effect:
    :class:`SharedRowPersonPoint` where both kernels are a constant plus one SE of
    the same lengthscale (the console's), else :class:`PersonPoint`."""
    if SharedRowPersonPoint.fits(state.kernel, state.correlation):
        return SharedRowPersonPoint.of(state)
    return PersonPoint.of(state)


@dataclass(frozen=True)
class PersonPoint:
    """:meth:`models.hierarchy.PersonEffect.predict` for one point, from the
    effect's conditioned state (see there for the model), for any two kernels.

    Build with :meth:`of` (or :func:`person_point`). The two kernels (the
    person's and the population's correlation) share the squared distances.
    """

    X: Array  # (m, D) the person's (weighted) inputs
    x_sq: Array  # (m,)
    kernel: KernelTerms
    correlation: KernelTerms
    sd_scaled: Array  # (d, m): the population's sd at the answers over √(corr. prior var)
    inv_alpha: Array  # (d, m, m + 1): [inverse Gram | alpha]

    @classmethod
    def of(cls, state: PersonState) -> PersonPoint:
        inv, alpha = state.inv, state.alpha
        return cls(
            X=state.X,
            x_sq=(state.X * state.X).sum(1),
            kernel=state.kernel,
            correlation=state.correlation,
            sd_scaled=np.ascontiguousarray(state.sd.T / np.sqrt(state.corr_diag)),
            inv_alpha=np.ascontiguousarray(np.concatenate([inv, alpha[:, :, None]], axis=2)),
        )

    def __call__(self, x: Array, pop_var: Array) -> tuple[Array, Array]:
        """Shift of the mean and the total epistemic variance ``(d,)`` at ``x (D,)``."""
        num_inputs = x.shape[0]
        m = self.x_sq.shape[0]
        kern, corr = self.kernel, self.correlation
        xx = float(x @ x)
        dot = self.X @ x
        half_sq = dot - 0.5 * (xx + self.x_sq)  # −½ squared distance
        np.minimum(half_sq, 0.0, out=half_sq)
        k = kern.row(half_sq, dot, num_inputs)
        kc = corr.row(half_sq, dot, num_inputs)
        sd = np.sqrt(np.maximum(pop_var, 0.0))
        sd *= 1.0 / math.sqrt(corr.diag(xx, num_inputs))
        cross = np.multiply(self.sd_scaled, sd[:, None])  # (d, m)
        cross *= kc
        cross += k
        t = np.matmul(cross[:, None, :], self.inv_alpha)  # (d, 1, m + 1)
        reduce = np.matmul(t[:, :, :m], cross[:, :, None])[:, 0, 0]
        prior = kern.diag(xx, num_inputs) + pop_var
        prior -= reduce
        return t[:, 0, m], np.maximum(prior, 1e-12, out=prior)


@dataclass(frozen=True)
class SharedRowPersonPoint:
    """:class:`PersonPoint` where both kernels are ``c + s · e`` with one SE row ``e``
    (no linear part, one lengthscale): the console's kernels.

    Then everything is a polynomial in the row ``ē = (1, e₁ … e_m)`` and in the
    population's sd at the query, ``σ_i = √v_i`` per output ``i``. With
    ``K = [c 1 | s I]`` and ``K_c`` alike (so ``k = K ē``, ``k_c = K_c ē``), ``r`` the
    correlation kernel's prior sd (a constant) and ``D_i`` the diagonal of the
    population's sd at the answers over ``r``, the cross-covariance is
    ``(K + (σ_i / r) D_i K_c) ē``, so with ``G_i = D_i K_c / r``

        mean_i = ēᵀ (Kᵀα_i) + σ_i ēᵀ (G_iᵀ α_i)
        var_i  = v_i + c + s − ēᵀ A0_i ē − σ_i ēᵀ A1_i ē − σ_i² ēᵀ A2_i ē,

    ``A0_i = Kᵀ P_i K``, ``A1_i = Kᵀ P_i G_i + (·)ᵀ``, ``A2_i = G_iᵀ P_i G_i`` with
    ``P_i`` the inverse Gram; the person kernel's prior variance ``c + s`` is taken
    into ``A0_i`` (its ``ē₀ē₀`` entry, ``ē₀ = 1``), and the signs into all three.
    The matrices are built once per state (:meth:`of`); a query costs one
    exponential and two small products. As in :class:`PopulationPoint`, the
    squared distance is not clamped at 0.
    """

    X_scaled: Array  # (m + 1, D): a zero row, then X / ℓ²
    half_sq: Array  # (m + 1,): 0, then −½ ‖X_j‖² / ℓ²
    half_inv_ls_sq: float
    quad: Array  # (3d(m + 1) + 2d, m + 1): c + s − A0_i, −A1_i, −A2_i, then the mean rows

    @staticmethod
    def fits(kernel: KernelTerms, correlation: KernelTerms) -> bool:
        """Whether the two kernels share their row (see the class docstring)."""
        return (
            kernel.linear_var == 0.0
            and correlation.linear_var == 0.0
            and kernel.inv_ls_sq == correlation.inv_ls_sq
        )

    @classmethod
    def of(cls, state: PersonState) -> SharedRowPersonPoint:
        X, kernel, correlation = state.X, state.kernel, state.correlation
        if not cls.fits(kernel, correlation):
            raise ValueError("kernel and correlation must be constant + SE of one lengthscale")
        inv, alpha = state.inv, state.alpha
        m, num_inputs = X.shape
        d = alpha.shape[0]
        inv_ls_sq = kernel.inv_ls_sq

        def affine(terms: KernelTerms) -> Array:  # (m, m + 1): [c 1 | s I]
            out: Array = np.c_[np.full(m, terms.constant_var), terms.se_var * np.eye(m)]
            return out

        K = affine(kernel)
        r = math.sqrt(correlation.diag(0.0, num_inputs))
        scaled_sd = state.sd.T / (r * np.sqrt(state.corr_diag))  # (d, m): D_i / r
        G = scaled_sd[:, :, None] * affine(correlation)  # (d, m, m + 1)
        PK = inv @ K  # (d, m, m + 1)
        PG = inv @ G
        a0 = -(K.T @ PK)
        a0[:, 0, 0] += kernel.diag(0.0, num_inputs)
        a1 = K.T @ PG
        a1 = -(a1 + a1.transpose(0, 2, 1))
        a2 = -(G.transpose(0, 2, 1) @ PG)
        mean0 = alpha @ K  # (d, m + 1)
        mean1 = (alpha[:, None, :] @ G)[:, 0, :]
        quad = np.concatenate([a0, a1, a2], axis=0).reshape(3 * d * (m + 1), m + 1)
        return cls(
            X_scaled=np.ascontiguousarray(np.r_[np.zeros((1, num_inputs)), X * inv_ls_sq]),
            half_sq=np.r_[0.0, -0.5 * inv_ls_sq * (X * X).sum(1)],
            half_inv_ls_sq=0.5 * inv_ls_sq,
            quad=np.ascontiguousarray(np.concatenate([quad, mean0, mean1], axis=0)),
        )

    def __call__(self, x: Array, pop_var: Array) -> tuple[Array, Array]:
        """Shift of the mean and the total epistemic variance ``(d,)`` at ``x (D,)``."""
        d = pop_var.shape[0]
        width = self.half_sq.shape[0]  # m + 1
        arg = self.X_scaled @ x
        arg += self.half_sq
        arg -= self.half_inv_ls_sq * float(x @ x)
        row = np.exp(arg, out=arg)
        row[0] = 1.0
        y = self.quad @ row  # (3d(m + 1) + 2d,)
        q = y[: 3 * d * width].reshape(3 * d, width) @ row  # (3d,): ēᵀA0ē, ēᵀA1ē, ēᵀA2ē
        sigma = np.sqrt(np.maximum(pop_var, 0.0))
        mean = y[-d:]
        mean *= sigma
        mean += y[-2 * d : -d]
        var = q[2 * d :] * sigma  # Horner in σ
        var += q[d : 2 * d]
        var *= sigma
        var += q[:d]
        var += pop_var
        return mean, np.maximum(var, 1e-12, out=var)


@dataclass(frozen=True)
class FixedPoint:
    """:meth:`models.hierarchy.FixedGP.predict_link` for one point."""

    X: Array  # (n, D)
    x_sq: Array  # (n,)
    kernel: KernelTerms
    inv_alpha: Array  # (n, n + d): [inverse Gram | alpha]
    prior_mean: Array  # (d,)
    noise_var: float

    def __call__(self, x: Array) -> tuple[Array, Array, Array]:
        """Mean, var_f, var_y ``(d,)`` in link units at ``x (D,)``."""
        num_inputs = x.shape[0]
        n = self.x_sq.shape[0]
        dot = self.X @ x
        xx = float(x @ x)
        half_sq = dot - 0.5 * (xx + self.x_sq)
        np.minimum(half_sq, 0.0, out=half_sq)
        k = self.kernel.row(half_sq, dot, num_inputs)
        t = k @ self.inv_alpha
        var = max(self.kernel.diag(xx, num_inputs) - float(t[:n] @ k), 1e-12)
        var_f = np.full(self.prior_mean.shape[0], var)
        return self.prior_mean + t[n:], var_f, var_f + self.noise_var
