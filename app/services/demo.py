"""The demo study that ``make run`` starts with."""

from __future__ import annotations

import logging

from app.core.ids import new_id
from app.schemas import StudyConfig
from db import Database
from db.records import create_study, find_study_by_name

logger = logging.getLogger(__name__)

DEMO_STUDY_NAME = "Demo: flooded town"


def ensure_demo_study(database: Database) -> str:
    """The id of the demo study, created on first start."""
    existing = find_study_by_name(database, DEMO_STUDY_NAME)
    if existing is not None:
        return str(existing["id"])
    study_id = new_id("st")
    config = StudyConfig(scene_types=["city_block", "park", "forest", "river"])
    create_study(database, study_id, DEMO_STUDY_NAME, config.model_dump())
    logger.info("created the demo study %s", study_id)
    return study_id
