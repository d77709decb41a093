"""A fused SE-ARD (+ optional linear) kernel for the latent GPs.

``k_l(x, x') = s_l exp(-½ ‖(x − x') / ℓ_l‖²) + v_l xᵀx'`` computed in one dense
forward. Same maths as ``ScaleKernel(RBFKernel) + LinearKernel`` in GPyTorch,
with a fraction of the bookkeeping per call, which matters on the training hot
path (hundreds of iterations on a 2-core machine).
"""

from __future__ import annotations

from typing import Any

import gpytorch
import torch
from gpytorch.constraints import Positive
from torch import Tensor


class SEPlusLinearKernel(gpytorch.kernels.Kernel):  # type: ignore[misc]
    """Batch of ``L`` kernels on ``D``-dimensional inputs.

    Args:
        num_features: ``D`` (one lengthscale per feature, ARD).
        batch_shape: ``torch.Size([L])``.
        linear: include the linear term ``v_l xᵀx'``.
    """

    has_lengthscale = True

    def __init__(self, *, num_features: int, batch_shape: torch.Size, linear: bool) -> None:
        super().__init__(ard_num_dims=num_features, batch_shape=batch_shape)
        self.linear = linear
        self.register_parameter("raw_outputscale", torch.nn.Parameter(torch.zeros(batch_shape)))
        self.register_constraint("raw_outputscale", Positive())
        self.register_parameter(
            "raw_variance", torch.nn.Parameter(torch.zeros(batch_shape), requires_grad=linear)
        )
        self.register_constraint("raw_variance", Positive())

    @property
    def outputscale(self) -> Tensor:
        """``(L,)`` SE output scale ``s_l``."""
        out: Tensor = self.raw_outputscale_constraint.transform(self.raw_outputscale)
        return out

    @outputscale.setter
    def outputscale(self, value: Tensor) -> None:
        self.initialize(raw_outputscale=self.raw_outputscale_constraint.inverse_transform(value))

    @property
    def variance(self) -> Tensor:
        """``(L,)`` linear-term variance ``v_l`` (zeros when ``linear`` is False)."""
        if not self.linear:
            return torch.zeros_like(self.raw_variance)
        out: Tensor = self.raw_variance_constraint.transform(self.raw_variance)
        return out

    @variance.setter
    def variance(self, value: Tensor) -> None:
        self.initialize(raw_variance=self.raw_variance_constraint.inverse_transform(value))

    def forward(self, x1: Tensor, x2: Tensor, diag: bool = False, **params: Any) -> Tensor:
        """``(L, n1, n2)`` covariance, or ``(L, n)`` with ``diag`` (pairs ``x1[i], x2[i]``)."""
        ls = self.lengthscale  # (L, 1, D)
        a, b = x1 / ls, x2 / ls
        scale = self.outputscale.unsqueeze(-1)  # (L, 1)
        if diag:
            k = scale * torch.exp(-0.5 * ((a - b) ** 2).sum(-1))
            if self.linear:
                k = k + self.variance.unsqueeze(-1) * (x1 * x2).sum(-1)
            return k
        sq = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1).unsqueeze(-2) - 2.0 * a @ b.mT
        k = scale.unsqueeze(-1) * torch.exp(-0.5 * sq.clamp_min(0.0))
        if self.linear:
            k = k + self.variance.unsqueeze(-1).unsqueeze(-1) * (x1 @ x2.mT)
        return k
