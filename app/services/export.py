"""The dataset export as the console serves it: :func:`db.export.export_study` given the
simulator's vocabulary (``db`` imports nothing of ``sim``): the formation prototypes'
names, and the name, unit and meaning of every entry of the ``features`` and
``descriptors`` lists, read from where the mission computes them
(:data:`sim.features.FEATURE_NAMES`, :data:`sim.descriptors.DESCRIPTOR_NAMES`)."""

from __future__ import annotations

from db import Database
from db import export as db_export
from db.codebook import Element
from sim.behaviour import FORMATION_PROTOTYPES
from sim.descriptors import DESCRIPTOR_MEANINGS, DESCRIPTOR_NAMES, DESCRIPTOR_UNITS
from sim.features import FEATURE_MEANINGS, FEATURE_NAMES, FEATURE_UNITS


def vector_elements() -> dict[str, list[Element]]:
    """``{"features": [...], "descriptors": [...]}``: each list's entries in order.

    A descriptor's unit is its value's before standardising (the stored value is
    ``(value - site mean) / site spread``)."""
    return {
        "features": [
            {"name": n, "unit": FEATURE_UNITS[n], "meaning": FEATURE_MEANINGS[n]}
            for n in FEATURE_NAMES
        ],
        "descriptors": [
            {
                "name": n,
                "unit": DESCRIPTOR_UNITS[n],
                "meaning": f"{DESCRIPTOR_MEANINGS[n]} (standardised with the site's statistics)",
            }
            for n in DESCRIPTOR_NAMES
        ],
    }


def export_study(
    database: Database,
    study_id: str,
    fmt: db_export.ExportFormat,
    *,
    include_demo: bool = False,
) -> bytes:
    """The study's zip (:func:`db.export.export_study`) with the simulator's names.

    Raises:
        db.NotFound: no such study.
        ValueError: ``fmt`` is not csv or jsonl.
    """
    return db_export.export_study(
        database,
        study_id,
        fmt,
        formation_names={p.code: p.name for p in FORMATION_PROTOTYPES},
        elements=vector_elements(),
        include_demo=include_demo,
    )
