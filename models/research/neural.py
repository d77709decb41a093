"""Neural-network baseline (the paper's "neural network regression", §IV).

A small deep ensemble of torch MLPs (``D → H → H → d``, tanh), trained with
Adam on the masked squared error of standardised outputs. The spread of the
members is the epistemic variance; the residual variance of the ensemble mean
is the (homoscedastic) noise. Updates fine-tune the members, warm-started.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from models._arrays import Standardiser, appended, as_matrix, check_training
from models.base import NotFittedError, Prediction

Array = NDArray[np.float64]


class _Ensemble(torch.nn.Module):
    """``members`` MLPs evaluated together with batched matmuls."""

    def __init__(
        self,
        members: int,
        num_features: int,
        hidden: int,
        num_outputs: int,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        sizes = [num_features, hidden, hidden, num_outputs]
        self.weights = torch.nn.ParameterList()
        self.biases = torch.nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(sizes):
            w = torch.randn(members, fan_in, fan_out, generator=generator) / np.sqrt(fan_in)
            self.weights.append(torch.nn.Parameter(w))
            self.biases.append(torch.nn.Parameter(torch.zeros(members, 1, fan_out)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(E, n, d)`` outputs for ``x (n, D)``."""
        h = x.unsqueeze(0).expand(self.weights[0].shape[0], -1, -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = torch.tanh(h)
        return h


class NeuralPreference:
    """MLP-ensemble regression with the :class:`~models.base.PreferenceModel` interface.

    Args:
        hidden: units per hidden layer.
        members: ensemble size (for ``var_f``).
        iterations: Adam steps in :meth:`fit`; ``update_steps`` per :meth:`update`.
        lr: Adam learning rate; ``weight_decay`` its L2 penalty.
        seed: seeds initialisation.
    """

    min_rows: ClassVar[int] = 2

    def __init__(
        self,
        *,
        hidden: int = 64,
        members: int = 5,
        iterations: int = 500,
        update_steps: int = 30,
        lr: float = 0.01,
        weight_decay: float = 1e-4,
        seed: int = 0,
        num_latents: int | None = None,
        num_inducing: int | None = None,
    ) -> None:
        if hidden < 1 or members < 2 or iterations < 1 or update_steps < 0:
            raise ValueError("hidden, iterations must be >= 1, members >= 2, update_steps >= 0")
        self.config: dict[str, Any] = {
            "hidden": int(hidden),
            "members": int(members),
            "iterations": int(iterations),
            "update_steps": int(update_steps),
            "lr": float(lr),
            "weight_decay": float(weight_decay),
            "seed": int(seed),
        }
        self._std: Standardiser | None = None
        self._net: _Ensemble | None = None
        self._opt: torch.optim.Optimizer | None = None
        self._X: Array = np.zeros((0, 0))
        self._Y: Array = np.zeros((0, 0))
        self._mask: NDArray[np.bool_] = np.zeros((0, 0), dtype=bool)
        self._noise: Array = np.zeros(0)

    @property
    def num_data(self) -> int:
        return int(self._X.shape[0])

    @property
    def prior_var(self) -> Array:
        """``(d,)`` the outputs' data variance (the spread of a standardised output is 1)."""
        std = self._require()
        out: Array = std.y_sd**2
        return out

    def _require(self) -> Standardiser:
        if self._std is None or self._net is None:
            raise NotFittedError("NeuralPreference is not fitted; call fit(X, Y) first")
        return self._std

    def fit(self, X: ArrayLike, Y: ArrayLike, mask: ArrayLike | None = None) -> None:
        """Train on ``X (n, D)``, ``Y (n, d)``, ``mask (n, d)`` from a fresh initialisation."""
        Xa, Ya, Ma = check_training(X, Y, mask, min_rows=self.min_rows)
        cfg = self.config
        gen = torch.Generator().manual_seed(cfg["seed"])
        self._std = Standardiser.from_data(Xa, Ya, Ma)
        self._X, self._Y, self._mask = Xa, Ya, Ma
        self._net = _Ensemble(cfg["members"], Xa.shape[1], cfg["hidden"], Ya.shape[1], gen)
        self._opt = torch.optim.AdamW(
            self._net.parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"]
        )
        self._train(cfg["iterations"])

    def update(self, X_new: ArrayLike, Y_new: ArrayLike, mask: ArrayLike | None = None) -> None:
        """Append ``X_new (k, D)``, ``Y_new (k, d)`` and fine-tune (warm start)."""
        self._require()
        self._X, self._Y, self._mask = appended((self._X, self._Y, self._mask), X_new, Y_new, mask)
        self._train(self.config["update_steps"])

    def _train(self, steps: int) -> None:
        std = self._require()
        assert self._net is not None and self._opt is not None
        xs = torch.from_numpy(std.x(self._X)).float()
        ys = torch.from_numpy(np.where(self._mask, std.y(self._Y), 0.0)).float()
        ms = torch.from_numpy(self._mask).float()
        count = ms.sum(0).clamp(min=1.0)
        self._net.train()
        for _ in range(steps):
            self._opt.zero_grad(set_to_none=True)
            err = (self._net(xs) - ys) ** 2 * ms
            loss = (err.sum(1) / count).sum()
            loss.backward()
            self._opt.step()
        with torch.no_grad():
            mean = self._net(xs).mean(0)
            resid = ((mean - ys) ** 2 * ms).sum(0) / count
        self._noise = np.maximum(resid.double().numpy(), 1e-6)

    def predict(self, X: ArrayLike) -> Prediction:
        """Mean, var_f (ensemble spread), var_y ``(n, d)`` in raw units at ``X (n, D)``."""
        std = self._require()
        assert self._net is not None
        Xa = as_matrix(X, "X", cols=self._X.shape[1])
        with torch.no_grad():
            out = self._net(torch.from_numpy(std.x(Xa)).float()).double().numpy()
        mean = out.mean(0) * std.y_sd + std.y_mean
        var_f = out.var(0, ddof=1) * std.y_sd**2
        return Prediction(mean=mean, var_f=var_f, var_y=var_f + self._noise * std.y_sd**2)

    def save(self, path: Path | str) -> None:
        """Write weights, data and configuration (a torch file)."""
        std = self._require()
        assert self._net is not None
        state = {
            "config": json.dumps(self.config),
            "std": json.dumps(std.to_dict()),
            "net": self._net.state_dict(),
            "X": torch.from_numpy(self._X),
            "Y": torch.from_numpy(self._Y),
            "mask": torch.from_numpy(self._mask),
            "noise": torch.from_numpy(self._noise),
        }
        torch.save(state, Path(path))

    @classmethod
    def load(cls, path: Path | str) -> NeuralPreference:
        state = torch.load(Path(path), weights_only=True)
        model = cls(**json.loads(state["config"]))
        cfg = model.config
        model._std = Standardiser.from_dict(json.loads(state["std"]))
        model._X, model._Y = state["X"].numpy().copy(), state["Y"].numpy().copy()
        model._mask, model._noise = state["mask"].numpy().copy(), state["noise"].numpy().copy()
        model._net = _Ensemble(cfg["members"], model._X.shape[1], cfg["hidden"], model._Y.shape[1])
        model._net.load_state_dict(state["net"])
        model._opt = torch.optim.AdamW(
            model._net.parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"]
        )
        return model
