"""A study's site, generated once per process and shared by every mission and view.

A site and what is derived from it (its :class:`~sim.occupancy.ObstacleSet` and its
:class:`~sim.descriptors.PlaceDescriptors` raster) are deterministic functions of
``(seed, scene_types, size_m)``, and building them takes about a second. Every
session of a study flies the same site, so :func:`shared_site` builds them once per
key and hands every caller the same objects: a small bounded LRU
(:data:`MAX_ENTRIES`), thread-safe, and two threads asking for the same key at once
build it once (the second waits for the first; different keys build in parallel).

The shared objects are read-only in use: every array in them is marked
non-writeable, so a consumer that writes into one raises ``ValueError`` instead of
corrupting another session's site. What each session changes (its pybullet world,
coverage, navigator, swarm) is its own.

Usage::

    shared = shared_site(config.seed, scene_types=config.scene_types, size_m=config.size_m)
    shared.site, shared.obstacles, shared.places
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, fields
from typing import Final

import numpy as np

from sim.descriptors import PlaceDescriptors, compute_place_descriptors
from sim.occupancy import ObstacleSet
from sim.site import SCENE_TYPES, Site, generate_site

MAX_ENTRIES: Final = 8
"""Sites kept at once (a console runs a handful of studies; each entry is ~10 MB)."""

SiteKey = tuple[int, tuple[str, ...], float]


@dataclass(frozen=True, eq=False)
class SharedSite:
    """A site and what every mission derives from it; every array is read-only.

    Attributes:
        site: the generated site.
        obstacles: its obstacles as arrays.
        places: its place-descriptor raster.
    """

    site: Site
    obstacles: ObstacleSet
    places: PlaceDescriptors


def site_key(
    seed: int, *, scene_types: tuple[str, ...] | None = None, size_m: float = 400.0
) -> SiteKey:
    """The cache key of a site: ``None`` scene types mean all eight, as in
    :func:`~sim.site.generate_site`."""
    types = SCENE_TYPES if scene_types is None else tuple(scene_types)
    return (int(seed), types, float(size_m))


def _freeze(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, np.ndarray):
            value.flags.writeable = False


def _freeze_all(shared: SharedSite) -> None:
    for body in shared.site.bodies:
        _freeze(body)
    _freeze(shared.site)
    _freeze(shared.obstacles)
    _freeze(shared.places)


def build_shared_site(
    seed: int, *, scene_types: tuple[str, ...] | None = None, size_m: float = 400.0
) -> SharedSite:
    """Build a :class:`SharedSite` afresh (not cached), its arrays made read-only.

    Raises:
        ValueError: as :func:`~sim.site.generate_site` does on bad arguments.
    """
    site = generate_site(seed, scene_types=scene_types, size_m=size_m)
    shared = SharedSite(
        site=site,
        obstacles=ObstacleSet.from_site(site),
        places=compute_place_descriptors(site),
    )
    _freeze_all(shared)
    return shared


class _Entry:
    """One key's slot: built once under its own lock."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.value: SharedSite | None = None


_LOCK = threading.Lock()
_ENTRIES: OrderedDict[SiteKey, _Entry] = OrderedDict()
_builds = 0


def _entry(key: SiteKey) -> _Entry:
    """The slot of ``key``, made (evicting the least recently used) or marked used."""
    with _LOCK:
        entry = _ENTRIES.get(key)
        if entry is None:
            entry = _ENTRIES[key] = _Entry()
            while len(_ENTRIES) > MAX_ENTRIES:
                _ENTRIES.popitem(last=False)
        else:
            _ENTRIES.move_to_end(key)
        return entry


def shared_site(
    seed: int, *, scene_types: tuple[str, ...] | None = None, size_m: float = 400.0
) -> SharedSite:
    """The shared site of ``(seed, scene_types, size_m)``, built on first use.

    Arguments as :func:`~sim.site.generate_site`. A failed build (bad arguments)
    is not cached.

    Raises:
        ValueError: as :func:`~sim.site.generate_site` does on bad arguments.
    """
    global _builds
    key = site_key(seed, scene_types=scene_types, size_m=size_m)
    entry = _entry(key)
    with entry.lock:
        if entry.value is None:
            try:
                entry.value = build_shared_site(key[0], scene_types=key[1], size_m=key[2])
            except BaseException:
                with _LOCK:
                    if _ENTRIES.get(key) is entry:
                        del _ENTRIES[key]
                raise
            with _LOCK:
                _builds += 1
        return entry.value


def install(shared: SharedSite, key: SiteKey) -> SharedSite:
    """Cache ``shared``, built elsewhere (in another process, handed over by Ray's object
    store), as the site of ``key`` (:func:`site_key`), so that :func:`shared_site` here
    finds it instead of building it; a site cached already under ``key`` is kept.
    Returns the one cached. Its arrays are made read-only if they are not."""
    _freeze_all(shared)
    entry = _entry(key)
    with entry.lock:
        if entry.value is None:
            entry.value = shared
        return entry.value


def builds() -> int:
    """How many sites :func:`shared_site` has built in this process (for tests and
    benchmarks)."""
    with _LOCK:
        return _builds


def clear() -> None:
    """Forget every cached site (the next :func:`shared_site` builds afresh)."""
    with _LOCK:
        _ENTRIES.clear()
