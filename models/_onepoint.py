"""One-point prediction of :class:`~models.hierarchy.HierarchicalPreference`, lean.

The console asks the live study's model for one place per decision per
session. The general ``(n, D)`` code paths cost a few dozen small numpy calls
each (population, participant effect, output mapping), about 0.1 ms for one
point, most of it per-call overhead. The classes here fold everything that
does not depend on the query point into arrays once per model state (rebuilt
when the state changes), and share what both kernels of a participant effect
need (the squared distances to the person's answers), so one point costs a
handful of small matrix products. The results equal the general paths' to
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
    ``s_l · exp(−½ max(‖x‖² + ‖z‖² − 2 xᵀz, 0))``; ``s_l`` is folded into the
    cached matrices (``k = s_l k̃`` gives ``kᵀBk = k̃ᵀ(s_l² B)k̃`` and
    ``kᵀa = k̃ᵀ(s_l a)``), so the row costs an exponential and nothing more.
    """

    source: CachedPredictor
    proj: Array  # (D, L·M [+ L·M] + 2d): SE cross terms, linear ones, then out_proj
    bias: Array  # added to ``xc @ proj``: −½‖z‖² (SE), 0 (linear), out_bias, log_noise0
    half_sq_proj: Array  # (D, L + 1): −½ of sq_proj's SE columns, then its linear one
    noise_lo: Array  # (d,) the noise clamp, shifted by log_noise0
    noise_hi: Array
    lin_ratio: Array  # (L, 1): linear-kernel variance over the outputscale
    ba: Array  # (L, M, M + 1): [s² B | s a]
    num_inducing: int
    linear: bool

    @classmethod
    def of(cls, c: CachedPredictor) -> PopulationPoint:
        num_latents, num_inducing = c.b.shape[0], c.b.shape[1]
        width = c.proj.shape[2]
        num_features = c.proj.shape[1]
        # columns: every latent's SE cross terms, then every latent's linear ones (each
        # block contiguous), then out_proj
        blocks = [c.proj[:, :, :num_inducing].transpose(1, 0, 2)]
        if width > num_inducing:
            blocks.append(c.proj[:, :, num_inducing:].transpose(1, 0, 2))
        proj = np.concatenate([b.reshape(num_features, -1) for b in blocks] + [c.out_proj], axis=1)
        scale = c.outputscale[:, :, 0]  # (L, 1)
        half = c.sq_proj.copy()
        half[:, :num_latents] *= -0.5
        bias = np.zeros(proj.shape[1])
        bias[: num_latents * num_inducing] = -0.5 * c.z_sq[:, 0, :].ravel()
        d = c.out_bias.shape[0]
        bias[-2 * d :] = np.concatenate([c.out_bias, c.log_noise0])
        return cls(
            source=c,
            proj=np.ascontiguousarray(proj),
            bias=bias,
            half_sq_proj=half,
            noise_lo=c.noise_lo + c.log_noise0,
            noise_hi=c.noise_hi + c.log_noise0,
            lin_ratio=c.lin_var[:, None] / scale,
            ba=np.ascontiguousarray(
                np.concatenate([c.b * scale[:, :, None] ** 2, c.a * scale[:, :, None]], axis=2)
            ),
            num_inducing=num_inducing,
            linear=width > num_inducing,
        )

    def __call__(self, x: Array) -> tuple[Array, Array, Array]:
        """Mean, var_f, var_y ``(d,)`` at raw inputs ``x (D,)``."""
        c = self.source
        m, d = self.num_inducing, c.out_bias.shape[0]
        num_latents = c.k_xx0.shape[0]
        size = num_latents * m
        xc = x - c.x_mean
        t = xc @ self.proj
        t += self.bias
        half_norms = (xc * xc) @ self.half_sq_proj  # −½‖x_l‖² per latent, then ‖x_std‖²
        e = t[:size].reshape(num_latents, m)
        e += half_norms[:num_latents, None]
        np.minimum(e, 0.0, out=e)
        k = np.exp(e, out=e)  # the kernel row over the outputscale
        g_var = c.k_xx0
        if self.linear:
            k += self.lin_ratio * t[size : 2 * size].reshape(num_latents, m)
            g_var = g_var + half_norms[num_latents] * c.lin_var
        kb = np.matmul(k[:, None, :], self.ba)  # (L, 1, M + 1)
        g_var = g_var + np.matmul(kb[:, :, :m], k[:, :, None])[:, 0, 0]
        out = t[-2 * d :]
        mean = out[:d] + kb[:, 0, m] @ c.mix_mean
        var_f = np.maximum(g_var, 0.0, out=g_var) @ c.mix_var
        log_noise = np.minimum(np.maximum(out[d:], self.noise_lo), self.noise_hi)
        return mean, var_f, var_f + np.exp(log_noise, out=log_noise)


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
class PersonPoint:
    """:meth:`models.hierarchy.PersonEffect.predict` for one point, from the
    effect's conditioned state (see there for the model).

    Build with :meth:`of`. The two kernels (the person's and the population's
    correlation) share the squared distances, and their exponential too when
    their lengthscales agree (the console's do).
    """

    X: Array  # (m, D) the person's (weighted) inputs
    x_sq: Array  # (m,)
    kernel: KernelTerms
    correlation: KernelTerms
    sd_scaled: Array  # (d, m): the population's sd at the answers over √(corr. prior var)
    inv_alpha: Array  # (d, m, m + 1): [inverse Gram | alpha]
    shared_exp: bool
    X_over_ls_sq: Array  # (m, D)
    half_x_sq_over_ls_sq: Array  # (m,)

    @classmethod
    def of(
        cls,
        X: Array,
        kernel: KernelTerms,
        correlation: KernelTerms,
        corr_diag: Array,
        sd: Array,
        inv: Array,
        alpha: Array,
    ) -> PersonPoint:
        """From the inputs ``X (m, D)``, the correlation kernel's prior variance there
        ``corr_diag (m,)``, the population's sd ``sd (m, d)``, the inverse Grams
        ``inv (d, m, m)`` and ``alpha (d, m)``."""
        x_sq = (X * X).sum(1)
        return cls(
            X=X,
            x_sq=x_sq,
            kernel=kernel,
            correlation=correlation,
            sd_scaled=np.ascontiguousarray(sd.T / np.sqrt(corr_diag)),
            inv_alpha=np.ascontiguousarray(np.concatenate([inv, alpha[:, :, None]], axis=2)),
            shared_exp=kernel.inv_ls_sq == correlation.inv_ls_sq,
            X_over_ls_sq=X * kernel.inv_ls_sq,
            half_x_sq_over_ls_sq=-0.5 * kernel.inv_ls_sq * x_sq,
        )

    def __call__(self, x: Array, pop_var: Array) -> tuple[Array, Array]:
        """Shift of the mean and the total epistemic variance ``(d,)`` at ``x (D,)``."""
        num_inputs = x.shape[0]
        m = self.x_sq.shape[0]
        kern, corr = self.kernel, self.correlation
        xx = float(x @ x)
        if self.shared_exp and kern.linear_var == 0.0 and corr.linear_var == 0.0:
            # −½ max(squared distance, 0) / ℓ², from X / ℓ² and −½‖X‖² / ℓ² cached
            arg = self.X_over_ls_sq @ x
            arg += self.half_x_sq_over_ls_sq
            arg -= 0.5 * kern.inv_ls_sq * xx
            e = np.exp(np.minimum(arg, 0.0, out=arg), out=arg)
            k = kern.constant_var + kern.se_var * e
            kc = corr.constant_var + corr.se_var * e
        else:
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
