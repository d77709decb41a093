"""The hot-path predictor: a few cached numpy matrices (DESIGN §2.3).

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

from models._checks import Standardiser
from models._core import JITTER, LatentGPs, prior_mean
from models.likelihood import HeteroscedasticMixingLikelihood

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CachedPredictor:
    """Raw-unit predictions from cached matrices; no torch on the call path.

    Attributes:
        x_mean: ``(D,)`` feature location (raw units).
        gain: ``(L, D)`` ``1 / (x_sd · lengthscale_l)``, raw input to kernel coordinates.
        z_scaled: ``(L, M, D)`` inducing inputs in kernel coordinates.
        z_sq: ``(L, M)`` squared norms of ``z_scaled``.
        outputscale: ``(L, 1)`` SE output scale per latent.
        lin_var: ``(L, 1)`` linear-kernel variance; ``z_std (L, D, M)`` inducing inputs
            transposed and divided by ``x_sd``, so ``(x − x_mean) @ z_std`` is ``x_stdᵀ z``.
        lin_prior: ``(L, 1)`` ``v_l`` times the mean ``‖x_std‖²`` of the training inputs.
        lin: ``(L, D)`` linear prior mean weights on raw ``x - x_mean``; ``lin_bias (L, 1)``.
        a: ``(L, M)`` mean weights; ``b: (L, M, M)`` variance matrices.
        mix: ``(d, L)`` W; ``mix_sq`` its square.
        noise_alpha: ``(d,)``; ``noise_beta: (D, d)`` on raw ``x - x_mean`` (already / x_sd);
            ``noise_lo``, ``noise_hi``: ``(d,)`` bounds of ``βᵀx`` (the training range).
        y_mean, y_sd: ``(d,)`` output location and scale.
    """

    x_mean: Array
    x_sd: Array
    gain: Array
    z_scaled: Array
    z_sq: Array
    outputscale: Array
    lin_var: Array
    z_std: Array
    lin_prior: Array
    lin: Array
    lin_bias: Array
    a: Array
    b: Array
    mix_t: Array
    mix_sq_t: Array
    noise_alpha: Array
    noise_beta: Array
    noise_lo: Array
    noise_hi: Array
    y_mean: Array
    y_sd: Array
    y_var: Array

    def predict(self, X: Array) -> tuple[Array, Array, Array]:
        """Mean, var_f and var_y ``(n, d)`` in raw units for raw inputs ``X (n, D)``."""
        xc = X - self.x_mean  # (n, D)
        xs = xc[None, :, :] * self.gain[:, None, :]  # (L, n, D)
        cross = xs @ self.z_scaled.transpose(0, 2, 1)  # (L, n, M)
        sq = np.einsum("lnd,lnd->ln", xs, xs)[:, :, None] + self.z_sq[:, None, :] - 2.0 * cross
        k = self.outputscale[:, :, None] * np.exp(-0.5 * np.maximum(sq, 0.0))  # (L, n, M)
        k_xx = self.outputscale.T + JITTER  # (1, L)
        if self.lin_var.any():
            k = k + self.lin_var[:, :, None] * (xc @ self.z_std)
            xsd = xc / self.x_sd
            k_xx = k_xx + np.einsum("nd,nd->n", xsd, xsd)[:, None] * self.lin_var.T
        g_mean = xc @ self.lin.T + self.lin_bias.T + np.einsum("lnm,lm->nl", k, self.a)
        kb = k @ self.b  # (L, n, M)
        g_var = k_xx + np.einsum("lnm,lnm->nl", kb, k)
        mean = self.y_mean + (g_mean @ self.mix_t) * self.y_sd
        var_f = (np.maximum(g_var, 0.0) @ self.mix_sq_t) * self.y_var
        beta_x = np.clip(xc @ self.noise_beta, self.noise_lo, self.noise_hi)
        noise = np.exp(self.noise_alpha + beta_x) * self.y_var
        return mean, var_f, var_f + noise

    @property
    def prior_var(self) -> Array:
        """``(d,)`` prior variance of f per output, raw units squared."""
        prior = self.outputscale.T + JITTER + self.lin_prior.T
        out: Array = (prior @ self.mix_sq_t * self.y_var)[0]
        return out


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
    gain = 1.0 / (ls * std.x_sd[None, :])
    z_np = _np(z)
    z_scaled = z_np / ls[:, None, :]
    num_latents, num_features = ls.shape
    zero_x = torch.zeros(1, num_features, dtype=torch.float64)
    bias = _np(prior_mean(latents, zero_x))  # (L, 1)
    eye_x = torch.eye(num_features, dtype=torch.float64)
    lin = _np(prior_mean(latents, eye_x)) - bias  # (L, D) on standardised x
    mix = _np(lik.mixing)
    lin_var = _np(kern.variance).reshape(num_latents, 1)
    return CachedPredictor(
        x_mean=std.x_mean.copy(),
        x_sd=std.x_sd.copy(),
        gain=gain,
        z_scaled=z_scaled,
        z_sq=np.einsum("lmd,lmd->lm", z_scaled, z_scaled),
        outputscale=_np(kern.outputscale).reshape(num_latents, 1),
        lin_var=lin_var,
        z_std=np.ascontiguousarray(z_np.transpose(0, 2, 1) / std.x_sd[None, :, None]),
        lin_prior=lin_var * train_sq,
        lin=lin / std.x_sd[None, :],
        lin_bias=bias,
        a=_np(a),
        b=_np(b),
        mix_t=np.ascontiguousarray(mix.T),
        mix_sq_t=np.ascontiguousarray((mix**2).T),
        noise_alpha=_np(lik.noise_alpha),
        noise_beta=np.ascontiguousarray(_np(lik.noise_beta).T / std.x_sd[:, None]),
        noise_lo=_np(lik.beta_x_lo),
        noise_hi=_np(lik.beta_x_hi),
        y_mean=std.y_mean.copy(),
        y_sd=std.y_sd.copy(),
        y_var=std.y_sd**2,
    )
