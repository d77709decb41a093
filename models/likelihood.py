"""Heteroscedastic Gaussian likelihood with the LMC mixing f = W g inside it.

Paper §III-B, eq. (4)-(8); docs/method.md §3. The latent GPs ``g_l`` are independent
under the variational posterior, so at one input the mixed output
``f_i = Σ_l W_il g_l`` has mean ``Σ_l W_il μ_l`` and variance ``Σ_l W_il² v_l``,
and the expected log-likelihood under a diagonal Gaussian noise is closed form:

    E_q[log N(y_i | f_i, σ_i²)] = -½ [log 2π + log σ_i² + ((y_i - E f_i)² + Var f_i) / σ_i²]

with ``log σ_i²(x) = α_i + β_iᵀ x`` (x standardised). Masked outputs add nothing.
Mixing here instead of in ``LMCVariationalStrategy`` avoids the multitask
covariance bookkeeping and is the same maths.
"""

from __future__ import annotations

import math

import gpytorch
import torch
from torch import Tensor

_LOG_2PI = math.log(2.0 * math.pi)


class HeteroscedasticMixingLikelihood(gpytorch.likelihoods.Likelihood):  # type: ignore[misc]
    """``p(y | g, x) = Π_i N(y_i | (W g)_i, exp(α_i + β_iᵀ x))`` over observed outputs ``i``.

    Args:
        num_outputs: ``d``, number of outputs.
        num_latents: ``L``, number of latent GPs.
        num_features: ``D``, input dimension (for ``β``).
        heteroscedastic: when False, ``β`` is fixed at zero (homoscedastic noise).
    """

    def __init__(
        self, *, num_outputs: int, num_latents: int, num_features: int, heteroscedastic: bool = True
    ) -> None:
        super().__init__()
        self.num_outputs = num_outputs
        self.num_latents = num_latents
        self.heteroscedastic = heteroscedastic
        self.mixing = torch.nn.Parameter(torch.zeros(num_outputs, num_latents, dtype=torch.float64))
        self.noise_alpha = torch.nn.Parameter(torch.zeros(num_outputs, dtype=torch.float64))
        self.noise_beta = torch.nn.Parameter(
            torch.zeros(num_outputs, num_features, dtype=torch.float64),
            requires_grad=heteroscedastic,
        )
        # Bounds on the input-dependent part βᵀx (±inf while training). After a
        # fit they are set to its range over the training inputs, so the noise
        # in an unseen environment is not extrapolated beyond what was seen.
        inf = torch.full((num_outputs,), float("inf"), dtype=torch.float64)
        self.register_buffer("beta_x_lo", -inf.clone())
        self.register_buffer("beta_x_hi", inf.clone())

    def noise_parameters(self) -> list[torch.nn.Parameter]:
        """The parameters ``α``, ``β`` that the noise optimiser owns."""
        if self.heteroscedastic:
            return [self.noise_alpha, self.noise_beta]
        return [self.noise_alpha]

    def log_noise(self, x: Tensor) -> Tensor:
        """``(n, d)`` log noise variance ``α + clamp(x βᵀ)`` at standardised ``x (n, D)``."""
        beta_x = torch.clamp(x @ self.noise_beta.T, self.beta_x_lo, self.beta_x_hi)
        return self.noise_alpha + beta_x

    @torch.no_grad()  # type: ignore[misc]
    def set_noise_bounds(self, x: Tensor | None) -> None:
        """Bound ``βᵀx`` to its range over ``x (n, D)``; ``None`` removes the bounds."""
        if x is None:
            self.beta_x_lo.fill_(-float("inf"))
            self.beta_x_hi.fill_(float("inf"))
            return
        beta_x = x.to(self.noise_beta.dtype) @ self.noise_beta.T
        self.beta_x_lo.copy_(beta_x.min(dim=0).values)
        self.beta_x_hi.copy_(beta_x.max(dim=0).values)

    def mix(self, g_mean: Tensor, g_var: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and variance ``(n, d)`` of f from latent ``(L, n)`` mean and variance."""
        f_mean = g_mean.T @ self.mixing.T
        f_var = g_var.T @ (self.mixing**2).T
        return f_mean, f_var

    def expected_log_prob(  # type: ignore[override]
        self,
        observations: Tensor,
        function_dist: gpytorch.distributions.MultivariateNormal,
        *,
        x: Tensor,
        mask: Tensor,
        weights: Tensor | None = None,
    ) -> Tensor:
        """Sum over rows and observed outputs of the closed-form expected log-likelihood.

        Args:
            observations: ``(n, d)`` standardised outputs (masked entries arbitrary).
            function_dist: batch MVN over the ``L`` latents at the ``n`` inputs.
            x: ``(n, D)`` standardised inputs.
            mask: ``(n, d)`` boolean, True where observed.
            weights: optional ``(n,)`` row weights (minibatch scaling).
        """
        f_mean, f_var = self.mix(function_dist.mean, function_dist.variance)
        log_noise = self.log_noise(x)
        sq = (observations - f_mean) ** 2 + f_var
        ll = -0.5 * (_LOG_2PI + log_noise + sq * torch.exp(-log_noise))
        ll = torch.where(mask, ll, torch.zeros_like(ll))
        if weights is not None:
            ll = ll * weights.unsqueeze(-1)
        return ll.sum()

    def forward(  # type: ignore[override]
        self, function_samples: Tensor, *, x: Tensor
    ) -> torch.distributions.Distribution:
        """``p(y | g)`` for latent samples ``(..., L, n)``: independent normals ``(..., n, d)``."""
        f = function_samples.transpose(-1, -2) @ self.mixing.T
        scale = torch.exp(0.5 * self.log_noise(x))
        return torch.distributions.Independent(torch.distributions.Normal(f, scale), 1)
