"""Input validation and standardisation shared by every model.

Every public entry point validates its arrays here, so a bad input raises a
``ValueError`` that names the offending argument before any fitting starts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

_SD_FLOOR = 1e-8


def as_matrix(value: ArrayLike, name: str, *, cols: int | None = None) -> NDArray[np.float64]:
    """``value`` as a finite ``(n, cols)`` float64 array, else ``ValueError`` naming ``name``."""
    if type(value) is np.ndarray and value.dtype == np.float64:
        arr: NDArray[np.float64] = value  # the hot path: no conversion
    else:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a numeric array: {exc}") from exc
    if arr.ndim != 2:
        raise ValueError(f"{name} must be 2-D (n, columns), got shape {arr.shape}")
    if cols is not None and arr.shape[1] != cols:
        raise ValueError(f"{name} must have {cols} columns, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} has no rows")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def as_mask(
    mask: ArrayLike | None, shape: tuple[int, int], name: str = "mask"
) -> NDArray[np.bool_]:
    """``mask`` as an ``(n, d)`` boolean array (all True when ``None``); not all False."""
    if mask is None:
        return np.ones(shape, dtype=bool)
    arr = np.asarray(mask)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if arr.dtype != np.bool_:
        if not np.all(np.isin(arr, (0, 1))):
            raise ValueError(f"{name} must be boolean (True where observed)")
        arr = arr.astype(bool)
    if not arr.any():
        raise ValueError(f"{name} masks every output: nothing is observed")
    return arr


def check_training(
    X: ArrayLike,
    Y: ArrayLike,
    mask: ArrayLike | None,
    *,
    min_rows: int,
    num_features: int | None = None,
    num_outputs: int | None = None,
    names: tuple[str, str] = ("X", "Y"),
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Validate a training set: ``X (n, D)``, ``Y (n, d)``, ``mask (n, d)``.

    Masked entries of ``Y`` may be NaN (they are replaced by 0 and never used).
    """
    x_name, y_name = names
    Xa = as_matrix(X, x_name, cols=num_features)
    Ya_raw = np.asarray(Y, dtype=np.float64) if not isinstance(Y, np.ndarray) else Y
    if Ya_raw.ndim != 2 or Ya_raw.shape[0] != Xa.shape[0]:
        raise ValueError(f"{y_name} must have shape ({Xa.shape[0]}, d), got {np.shape(Y)}")
    if num_outputs is not None and Ya_raw.shape[1] != num_outputs:
        raise ValueError(f"{y_name} must have {num_outputs} columns, got shape {Ya_raw.shape}")
    m_name = "mask"
    M = as_mask(mask, (Ya_raw.shape[0], Ya_raw.shape[1]), m_name)
    Ya = np.array(Ya_raw, dtype=np.float64)
    if not np.all(np.isfinite(Ya[M])):
        raise ValueError(f"{y_name} contains NaN or inf in observed entries")
    Ya[~M] = 0.0
    if Xa.shape[0] < min_rows:
        raise ValueError(f"{x_name} has {Xa.shape[0]} rows; at least {min_rows} are needed")
    return Xa, Ya, M


def appended(
    old: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]],
    X_new: ArrayLike,
    Y_new: ArrayLike,
    mask: ArrayLike | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The training rows ``old = (X, Y, mask)`` with validated new rows appended.

    ``X_new (k, D)``, ``Y_new (k, d)`` and ``mask (k, d)`` must match the old
    rows' widths; errors name ``X_new`` / ``Y_new``.
    """
    X, Y, M = old
    Xa, Ya, Ma = check_training(
        X_new,
        Y_new,
        mask,
        min_rows=1,
        num_features=X.shape[1],
        num_outputs=Y.shape[1],
        names=("X_new", "Y_new"),
    )
    return np.vstack([X, Xa]), np.vstack([Y, Ya]), np.vstack([M, Ma])


@dataclass(frozen=True)
class Standardiser:
    """Affine maps to zero mean, unit spread: ``x_std = (x - x_mean) / x_sd``.

    Attributes:
        x_mean, x_sd: ``(D,)`` feature location and scale, in feature units.
        y_mean, y_sd: ``(d,)`` output location and scale, in output units.
    """

    x_mean: NDArray[np.float64]
    x_sd: NDArray[np.float64]
    y_mean: NDArray[np.float64]
    y_sd: NDArray[np.float64]

    @classmethod
    def from_data(
        cls,
        X: NDArray[np.float64],
        Y: NDArray[np.float64],
        mask: NDArray[np.bool_],
        *,
        y_sd_floor: NDArray[np.float64] | None = None,
    ) -> Standardiser:
        """Per-column statistics; outputs use only their observed entries.

        ``y_sd_floor (d,)``: the output scale is at least this (raw units).
        """
        x_mean = X.mean(axis=0)
        x_sd = X.std(axis=0)
        x_sd = np.where(x_sd > _SD_FLOOR, x_sd, 1.0)
        count = mask.sum(axis=0)
        y_mean = np.where(count > 0, (Y * mask).sum(axis=0) / np.maximum(count, 1), 0.0)
        resid = np.where(mask, Y - y_mean, 0.0)
        y_var = (resid**2).sum(axis=0) / np.maximum(count, 1)
        y_sd = np.sqrt(y_var)
        y_sd = np.where((count > 1) & (y_sd > _SD_FLOOR), y_sd, 1.0)
        if y_sd_floor is not None:
            y_sd = np.maximum(y_sd, y_sd_floor)
        return cls(x_mean, x_sd, y_mean, y_sd)

    def x(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        return (X - self.x_mean) / self.x_sd

    def y(self, Y: NDArray[np.float64]) -> NDArray[np.float64]:
        return (Y - self.y_mean) / self.y_sd

    def to_dict(self) -> dict[str, list[float]]:
        return {k: getattr(self, k).tolist() for k in ("x_mean", "x_sd", "y_mean", "y_sd")}

    @classmethod
    def from_dict(cls, d: dict[str, list[float]]) -> Standardiser:
        return cls(
            *(np.asarray(d[k], dtype=np.float64) for k in ("x_mean", "x_sd", "y_mean", "y_sd"))
        )
