"""A fused SE-ARD (+ optional linear, + optional offset) kernel for the latent GPs.

``k_l(x, x') = s_l exp(-½ ‖(x − x') / ℓ_l‖²) + v_l x_Lᵀx'_L + o_l x_Sᵀx'_S`` computed
in one dense forward, where ``L`` are the linear columns (all by default) and ``S``
the offset columns (the scene indicators: a one-hot group's columns give each group
its own offset of variance about ``o_l``). Same maths as ``ScaleKernel(RBFKernel) +
LinearKernel`` in GPyTorch, with a fraction of the bookkeeping per call, which
matters on the training hot path (hundreds of iterations on a 2-core machine).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gpytorch
import torch
from gpytorch.constraints import Positive
from torch import Tensor


def column_set(columns: Sequence[int], num_features: int, name: str) -> tuple[int, ...]:
    """``columns`` sorted without repeats, each in ``[0, num_features)``."""
    out = tuple(sorted({int(c) for c in columns}))
    if out and not (out[0] >= 0 and out[-1] < num_features):
        raise ValueError(f"{name} must lie in [0, {num_features}), got {tuple(columns)!r}")
    return out


def column_mask(columns: Sequence[int], num_features: int) -> Tensor:
    """``(num_features,)`` 1 at ``columns``, 0 elsewhere."""
    mask = torch.zeros(num_features, dtype=torch.float64)
    mask[list(columns)] = 1.0
    return mask


class MaskedLinearMean(gpytorch.means.LinearMean):  # type: ignore[misc]
    """gpytorch's ``LinearMean`` over some columns only (the others weigh 0)."""

    def __init__(self, num_features: int, columns: Sequence[int], batch_shape: torch.Size) -> None:
        super().__init__(num_features, batch_shape=batch_shape)
        self.register_buffer(
            "column_mask", column_mask(columns, num_features).unsqueeze(-1), persistent=False
        )

    def forward(self, x: Tensor) -> Tensor:
        weights = self.weights * self.column_mask.to(self.weights.dtype)
        res: Tensor = x.matmul(weights).squeeze(-1) + self.bias
        return res


class SEPlusLinearKernel(gpytorch.kernels.Kernel):  # type: ignore[misc]
    """Batch of ``L`` kernels on ``D``-dimensional inputs.

    Args:
        num_features: ``D`` (one lengthscale per feature, ARD).
        batch_shape: ``torch.Size([L])``.
        linear: include the linear term ``v_l x_Lᵀx'_L`` over the linear columns ``L``.
        offset_columns: the columns ``S`` of the offset term ``o_l x_Sᵀx'_S`` (empty:
            none). With the scene indicators as ``S`` the kernel can explain a step
            between scenes by the scenes themselves rather than by the place features,
            so a shape learned from between-scene differences is not carried into the
            places of a scene it has never seen.
        linear_columns: the columns ``L`` of the linear term (``None``: all).
    """

    has_lengthscale = True

    def __init__(
        self,
        *,
        num_features: int,
        batch_shape: torch.Size,
        linear: bool,
        offset_columns: tuple[int, ...] = (),
        linear_columns: tuple[int, ...] | None = None,
    ) -> None:
        super().__init__(ard_num_dims=num_features, batch_shape=batch_shape)
        self.linear = linear
        columns = column_set(offset_columns, num_features, "offset_columns")
        self.offset_columns = columns
        self.linear_columns = (
            tuple(range(num_features))
            if linear_columns is None
            else column_set(linear_columns, num_features, "linear_columns")
        )
        self.register_buffer("offset_mask", column_mask(columns, num_features), persistent=False)
        self.register_buffer(
            "linear_mask", column_mask(self.linear_columns, num_features), persistent=False
        )
        self.register_parameter("raw_outputscale", torch.nn.Parameter(torch.zeros(batch_shape)))
        self.register_constraint("raw_outputscale", Positive())
        self.register_parameter(
            "raw_variance", torch.nn.Parameter(torch.zeros(batch_shape), requires_grad=linear)
        )
        self.register_constraint("raw_variance", Positive())
        self.register_parameter(
            "raw_offset_var",
            torch.nn.Parameter(torch.zeros(batch_shape), requires_grad=bool(columns)),
        )
        self.register_constraint("raw_offset_var", Positive())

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

    @property
    def offset(self) -> bool:
        """Whether the offset term is on (``offset_columns`` given)."""
        return bool(self.offset_columns)

    @property
    def offset_var(self) -> Tensor:
        """``(L,)`` offset-term variance ``o_l`` (zeros without offset columns)."""
        if not self.offset:
            return torch.zeros_like(self.raw_offset_var)
        out: Tensor = self.raw_offset_var_constraint.transform(self.raw_offset_var)
        return out

    @offset_var.setter
    def offset_var(self, value: Tensor) -> None:
        self.initialize(raw_offset_var=self.raw_offset_var_constraint.inverse_transform(value))

    @property
    def has_dot(self) -> bool:
        """Whether the kernel has a dot-product part (linear or offset)."""
        return self.linear or self.offset

    def column_var(self) -> Tensor:
        """``(L, D)`` the dot-product part's variance per column:
        ``v_l 1[j ∈ L] + o_l 1[j ∈ S]``, so that part is ``Σ_j c_lj x_j x'_j``."""
        dtype = self.raw_variance.dtype
        out: Tensor = self.variance.unsqueeze(-1) * self.linear_mask.to(
            dtype
        ) + self.offset_var.unsqueeze(-1) * self.offset_mask.to(dtype)
        return out

    def forward(self, x1: Tensor, x2: Tensor, diag: bool = False, **params: Any) -> Tensor:
        """``(L, n1, n2)`` covariance, or ``(L, n)`` with ``diag`` (pairs ``x1[i], x2[i]``)."""
        ls = self.lengthscale  # (L, 1, D)
        a, b = x1 / ls, x2 / ls
        scale = self.outputscale.unsqueeze(-1)  # (L, 1)
        if diag:
            k = scale * torch.exp(-0.5 * ((a - b) ** 2).sum(-1))
            if self.has_dot:
                k = k + (x1 * x2 * self.column_var().unsqueeze(-2)).sum(-1)
            return k
        sq = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1).unsqueeze(-2) - 2.0 * a @ b.mT
        k = scale.unsqueeze(-1) * torch.exp(-0.5 * sq.clamp_min(0.0))
        if self.has_dot:
            k = k + (x1 * self.column_var().unsqueeze(-2)) @ x2.mT
        return k
