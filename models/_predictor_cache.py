"""The hot-path predictor: a few cached numpy matrices (docs/method.md §3).

Predictive equations of the whitened SVGP (Hensman et al. 2013), per latent:

    E g_l(x)   = μ_l(x) + k_l(x, Z)ᵀ a_l,                 a_l = L_l⁻ᵀ m_l
    Var g_l(x) = k_l(x, x) + ε + k_l(x, Z)ᵀ B_l k_l(x, Z),  B_l = L_l⁻ᵀ (S_l − I) L_l⁻¹

with ``L_l = chol(K_mm + εI)``; then ``f = W g`` and the raw-unit outputs.
The object is immutable, so a model swaps a whole new predictor in at once
and concurrent readers always see one consistent set of matrices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from models._arrays import Standardiser
from models._latents import JITTER, LatentGPs, prior_mean
from models.likelihood import HeteroscedasticMixingLikelihood

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CachedPredictor:
    """Raw-unit predictions from cached matrices; no torch on the call path.

    Everything that does not depend on the query is folded in at build time
    (standardisation, lengthscales, W, output scaling), so one prediction is a
    handful of small matmuls. With ``xc = x − x_mean`` (raw feature units):

    Attributes:
        x_mean: ``(D,)`` feature location.
        proj: ``(L, D, M)`` or ``(L, D, 2M)``: ``xc @ proj`` gives the SE cross term
            ``x_sᵀ z_s`` (kernel coordinates) and, with the linear kernel, ``x_stdᵀ z``.
        sq_proj: ``(D, L + 1)``: ``xc² @ sq_proj`` gives ``‖x_s,l‖²`` and ``‖x_std‖²``.
        z_sq: ``(L, 1, M)`` squared norms of the inducing inputs in kernel coordinates.
        outputscale: ``(L, 1, 1)``; ``lin_var``: ``(L,)`` linear-kernel variance (or zeros).
        k_xx0: ``(L,)`` ``s_l + jitter``.
        a: ``(L, M, 1)`` ``L⁻ᵀ m``; ``b``: ``(L, M, M)`` ``L⁻ᵀ (S − I) L⁻¹``.
        out_proj: ``(D, 2d)``: linear prior mean through W (raw units) and ``βᵀ`` per output.
        out_bias: ``(d,)``; ``mix_mean``: ``(L, d)`` ``Wᵀ · y_sd``; ``mix_var``: ``(L, d)``
            ``(W²)ᵀ · y_sd²``.
        log_noise0: ``(d,)`` ``α + log y_sd²``; ``noise_lo``, ``noise_hi``: ``(d,)`` bounds
            of ``βᵀx`` (its range over the training inputs).
        prior_var: ``(d,)`` prior variance of f per output, raw units squared.
    """

    x_mean: Array
    proj: Array
    sq_proj: Array
    z_sq: Array
    outputscale: Array
    lin_var: Array
    k_xx0: Array
    a: Array
    b: Array
    out_proj: Array
    out_bias: Array
    mix_mean: Array
    mix_var: Array
    log_noise0: Array
    noise_lo: Array
    noise_hi: Array
    prior_var: Array

    def predict(self, X: Array) -> tuple[Array, Array, Array]:
        """Mean, var_f and var_y ``(n, d)`` in raw units for raw inputs ``X (n, D)``."""
        xc = X - self.x_mean  # (n, D)
        num_latents, num_inducing = self.b.shape[0], self.b.shape[1]
        d = self.out_bias.shape[0]
        cross = xc @ self.proj  # (L, n, M or 2M)
        norms = (xc * xc) @ self.sq_proj  # (n, L + 1)
        sq = norms[:, :num_latents].T[:, :, None] + self.z_sq - 2.0 * cross[:, :, :num_inducing]
        k = self.outputscale * np.exp(-0.5 * np.maximum(sq, 0.0))  # (L, n, M)
        k_xx = self.k_xx0
        if cross.shape[2] > num_inducing:
            k = k + self.lin_var[:, None, None] * cross[:, :, num_inducing:]
            k_xx = k_xx + norms[:, num_latents:] * self.lin_var
        g_mean = (k @ self.a)[:, :, 0].T  # (n, L)
        g_var = k_xx + ((k @ self.b) * k).sum(axis=2).T  # (n, L)
        out = xc @ self.out_proj  # (n, 2d)
        mean = self.out_bias + out[:, :d] + g_mean @ self.mix_mean
        var_f = np.maximum(g_var, 0.0) @ self.mix_var
        beta_x = np.minimum(np.maximum(out[:, d:], self.noise_lo), self.noise_hi)
        noise = np.exp(self.log_noise0 + beta_x)
        return mean, var_f, var_f + noise


def _np(t: torch.Tensor) -> Array:
    return np.ascontiguousarray(t.detach().cpu().numpy().astype(np.float64))


@torch.no_grad()  # type: ignore[misc]
def build_cache(
    latents: LatentGPs,
    lik: HeteroscedasticMixingLikelihood,
    std: Standardiser,
    train_sq: float = 0.0,
) -> CachedPredictor:
    """Read the current parameters into a :class:`CachedPredictor`.

    ``train_sq`` is the mean ``‖x_std‖²`` over the training inputs (for the
    linear kernel's share of the prior variance).
    """
    strategy = latents.variational_strategy
    z = strategy.inducing_points.detach()
    kern = latents.covar_module
    k_mm = kern(z).to_dense()
    eye = torch.eye(k_mm.shape[-1], dtype=k_mm.dtype)
    chol = torch.linalg.cholesky(k_mm + JITTER * eye)
    dist = strategy._variational_distribution
    m = dist.variational_mean.detach()
    s_chol = torch.tril(dist.chol_variational_covar.detach())
    s = s_chol @ s_chol.mT
    a = torch.linalg.solve_triangular(chol.mT, m.unsqueeze(-1), upper=True).squeeze(-1)
    left = torch.linalg.solve_triangular(chol.mT, s - eye, upper=True)  # L⁻ᵀ (S − I)
    b = torch.linalg.solve_triangular(chol.mT, left.mT, upper=True)  # L⁻ᵀ (S − I) L⁻¹
    b = 0.5 * (b + b.mT)
    ls = _np(kern.lengthscale)[:, 0, :]  # (L, D)
    num_latents, num_features = ls.shape
    gain = 1.0 / (ls * std.x_sd[None, :])  # raw xc to kernel coordinates
    z_np = _np(z)  # (L, M, D) standardised
    z_scaled = z_np / ls[:, None, :]
    proj = gain[:, :, None] * z_scaled.transpose(0, 2, 1)  # (L, D, M)
    # the dot-product part (linear and offset terms) as Σ_j c_lj x_j z_j: its per-column
    # variances folded into the cross terms and the norms, lin_var then 1 per latent
    column_var = _np(kern.column_var()).reshape(num_latents, num_features)
    lin_var = np.ones(num_latents) if kern.has_dot else np.zeros(num_latents)
    sq_dot = np.zeros((num_features, 1))
    if kern.has_dot:
        z_std = z_np.transpose(0, 2, 1) / std.x_sd[None, :, None]
        proj = np.concatenate([proj, z_std * column_var[:, :, None]], axis=2)
        sq_dot = column_var.T / std.x_sd[:, None] ** 2
    zero_x = torch.zeros(1, num_features, dtype=torch.float64)
    bias = _np(prior_mean(latents, zero_x))[:, 0]  # (L,)
    eye_x = torch.eye(num_features, dtype=torch.float64)
    lin = (_np(prior_mean(latents, eye_x)) - bias[:, None]) / std.x_sd[None, :]  # (L, D) raw
    mix = _np(lik.mixing)  # (d, L)
    mix_mean = mix.T * std.y_sd[None, :]
    mix_var = (mix**2).T * (std.y_sd**2)[None, :]
    noise_beta = _np(lik.noise_beta).T / std.x_sd[:, None]  # (D, d) on raw xc
    outputscale = _np(kern.outputscale).reshape(num_latents)
    prior = outputscale + JITTER + column_var.mean(1) * train_sq
    return CachedPredictor(
        x_mean=std.x_mean.copy(),
        proj=np.ascontiguousarray(proj),
        sq_proj=np.ascontiguousarray(np.c_[(gain**2).T, sq_dot]),
        z_sq=np.einsum("lmd,lmd->lm", z_scaled, z_scaled)[:, None, :],
        outputscale=outputscale[:, None, None],
        lin_var=lin_var,
        k_xx0=outputscale + JITTER,
        a=_np(a)[:, :, None],
        b=_np(b),
        out_proj=np.ascontiguousarray(np.c_[lin.T @ mix_mean, noise_beta]),
        out_bias=std.y_mean + bias @ mix_mean,
        mix_mean=mix_mean,
        mix_var=mix_var,
        log_noise0=_np(lik.noise_alpha) + np.log(std.y_sd**2),
        noise_lo=_np(lik.beta_x_lo),
        noise_hi=_np(lik.beta_x_hi),
        prior_var=prior @ mix_var,
    )
