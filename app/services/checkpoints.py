"""Checkpoints of a study learner's learned population models, as stored in
``model_versions.params``.

A checkpoint is a zip archive: ``rows.npy``, the ``(n,)`` keys (:func:`row_key`) of
the population answers the models were trained on, in the order they learned them,
and one member per model (``model``: the condition's, ``schedule``: a yoked study's
plba schedule model) holding what the model's ``save`` writes. The keys let a
restarting learner check that every answer a checkpoint learned is still stored
(none withdrawn) and put its population in the checkpoint's order; the answers
stored since are then taught to the restored models as updates, as they were online.
"""

from __future__ import annotations

import hashlib
import io
import logging
import tempfile
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from db import Database
from db.live_loop import model_checkpoints, model_params
from models.hierarchy import HierarchicalPreference, LinkModel

logger = logging.getLogger(__name__)

ROWS_MEMBER = "rows.npy"
T = TypeVar("T")

Array = NDArray[np.float64]


class SavedModel(LinkModel, Protocol):
    """A :class:`~models.hierarchy.LinkModel` that writes itself to a file."""

    @property
    def num_data(self) -> int: ...
    def save(self, path: Path | str) -> None: ...


Loader = Callable[[Path], SavedModel]
"""Reads a model its class's ``save`` wrote (``PreferenceGP.load`` …)."""


def row_key(descriptors: ArrayLike, behaviour: ArrayLike) -> int:
    """A 64-bit key of one population answer: its descriptors ``(D,)`` and answered
    behaviour ``(5,)``, both as float64 (equal answers have equal keys)."""
    data = np.ascontiguousarray(descriptors, dtype=np.float64).tobytes()
    data += np.ascontiguousarray(behaviour, dtype=np.float64).tobytes()
    return int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "little")


@dataclass(frozen=True)
class Checkpoint:
    """Models read back from a checkpoint and the keys of the answers they learned."""

    models: dict[str, SavedModel]
    keys: tuple[int, ...]


class CheckpointError(ValueError):
    """A checkpoint cannot be read (a corrupt or foreign blob)."""


def to_bytes(models: Mapping[str, SavedModel], keys: Sequence[int]) -> bytes:
    """The checkpoint of ``models`` trained on the answers ``keys``, in that order."""
    buffer = io.BytesIO()
    rows = io.BytesIO()
    np.save(rows, np.asarray(keys, dtype=np.uint64), allow_pickle=False)
    with (
        zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive,
        tempfile.TemporaryDirectory() as tmp,
    ):
        archive.writestr(ROWS_MEMBER, rows.getvalue())
        for name, model in models.items():
            path = Path(tmp) / name
            model.save(path)
            archive.write(path, name)
    return buffer.getvalue()


def from_bytes(blob: bytes, loaders: Mapping[str, Loader]) -> Checkpoint:
    """Read a checkpoint; ``loaders`` names the loader of each model it may hold.

    Raises:
        CheckpointError: the blob is no checkpoint, holds a model ``loaders`` does not
            name, or a model or the keys cannot be read (the cause is chained).
    """
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as archive, tempfile.TemporaryDirectory() as tmp:
            names = [n for n in archive.namelist() if n != ROWS_MEMBER]
            unknown = sorted(set(names) - set(loaders))
            if unknown:
                raise CheckpointError(f"checkpoint holds unknown models {unknown}")
            keys = np.load(io.BytesIO(archive.read(ROWS_MEMBER)), allow_pickle=False)
            models: dict[str, SavedModel] = {}
            for name in names:
                path = Path(tmp) / name
                path.write_bytes(archive.read(name))
                models[name] = loaders[name](path)
    except CheckpointError:
        raise
    except Exception as exc:  # any failure to read it means the blob is unusable
        raise CheckpointError(f"checkpoint cannot be read: {exc!r}") from exc
    if keys.dtype != np.uint64 or keys.ndim != 1:
        raise CheckpointError(f"checkpoint rows have dtype {keys.dtype} and shape {keys.shape}")
    for name, model in models.items():
        if model.num_data != keys.shape[0]:
            raise CheckpointError(
                f"checkpoint model {name!r} learned {model.num_data} rows, its keys {keys.shape[0]}"
            )
    return Checkpoint(models=models, keys=tuple(int(k) for k in keys))


def checkpoint_order(checkpoint_keys: Sequence[int], keys: Sequence[int]) -> list[int] | None:
    """Indices into ``keys`` (the stored population answers) of the answers a checkpoint
    learned, in its order, followed by the answers it did not learn, in stored order;
    ``None`` when an answer it learned is no longer stored."""
    where: dict[int, list[int]] = {}
    for i, key in enumerate(keys):
        where.setdefault(key, []).append(i)
    for indices in where.values():
        indices.reverse()  # pop() takes the oldest equal answer first
    order: list[int] = []
    for key in checkpoint_keys:
        same = where.get(key)
        if not same:
            return None
        order.append(same.pop())
    taken = set(order)
    return order + [i for i in range(len(keys)) if i not in taken]


class Adopted:
    """A population model restored from a checkpoint, in the place of a fresh one.

    :class:`~models.hierarchy.HierarchicalPreference` fits the population model it
    makes (``make_learned``) once, on every population answer, when their number
    reaches its ``learn_after_rows``; made as ``lambda: Adopted(restored)``, that fit
    checks that they are as many answers as the restored model learned and trains
    nothing. Swap the restored model itself in afterwards (``replace_learned``).
    """

    def __init__(self, model: SavedModel) -> None:
        self.model = model

    def fit(self, X: Array, Y: Array) -> None:
        if X.shape[0] != self.model.num_data:
            raise CheckpointError(
                f"checkpoint learned {self.model.num_data} rows, the population has {X.shape[0]}"
            )
        self.model.predict_link(X[:1])  # the inputs have the checkpoint's columns

    def update(self, X_new: Array, Y_new: Array) -> None:
        self.model.update(X_new, Y_new)

    def predict_link(self, X: ArrayLike) -> tuple[Array, Array, Array]:
        return self.model.predict_link(X)


def teach_restored(
    models: Mapping[str, HierarchicalPreference], found: Checkpoint, X: Array, Y: Array
) -> None:
    """Teach fresh ``models`` (built to adopt ``found``'s models of the same names, see
    :class:`Adopted`) the population ``X (n, D)``, ``Y (n, 5)`` in
    :func:`checkpoint_order`: the checkpoint's answers, which its models take over
    untrained, then as updates the answers it did not learn.

    Raises:
        CheckpointError: a model did not adopt its checkpoint (it learned fewer answers
            than the model's ``learn_after_rows``).
    """
    k = len(found.keys)
    for name, model in models.items():
        model.add_population(X[:k], Y[:k])
        restored = found.models[name]
        learned = model.learned
        if not isinstance(learned, Adopted) or learned.model is not restored:
            raise CheckpointError(
                f"checkpoint {name!r} learned {k} rows, fewer than the "
                f"{model.learn_after_rows} its population model starts from"
            )
        model.replace_learned(restored)
        if k < X.shape[0]:
            model.add_population(X[k:], Y[k:])


Event = tuple[str, dict[str, object]]


def restore_newest(
    database: Database,
    *,
    study_id: str,
    condition: str,
    keys: Sequence[int],
    loaders: Mapping[str, Loader],
    install: Callable[[Checkpoint, list[int]], T],
    events: list[Event],
) -> tuple[int, T] | None:
    """Restore the newest checkpoint of ``condition`` that holds exactly the models
    ``loaders`` names and whose answers are all among ``keys`` (the stored population):
    ``install(checkpoint, order)`` (``order`` from :func:`checkpoint_order`) builds the
    models from it. Returns its id and what ``install`` returned, or ``None``.

    A checkpoint that cannot be read, or that ``install`` refuses (``ValueError`` or
    ``RuntimeError``), is skipped and appended to ``events`` as
    ``model_checkpoint_invalid``; the one restored, as ``model_checkpoint_loaded``.
    """
    for row in model_checkpoints(database, study_id, condition):
        version_id = int(row["id"])
        blob = model_params(database, version_id)
        if blob is None:
            continue
        try:
            found = from_bytes(blob, loaders)
            order = checkpoint_order(found.keys, keys)
            if order is None or set(found.models) != set(loaders):
                logger.info("checkpoint %s of %s is stale", version_id, study_id)
                continue
            installed = install(found, order)
        except (ValueError, RuntimeError) as exc:
            logger.warning("checkpoint %s of %s is unusable: %s", version_id, study_id, exc)
            payload = {"model_version": version_id, "condition": condition, "error": repr(exc)}
            events.append(("model_checkpoint_invalid", payload))
            continue
        payload = {
            "model_version": version_id,
            "condition": condition,
            "population_rows": len(found.keys),
            "added_rows": len(keys) - len(found.keys),
        }
        events.append(("model_checkpoint_loaded", payload))
        return version_id, installed
    return None
