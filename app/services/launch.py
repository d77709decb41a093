"""Building one session's mission: its :class:`SessionRunner` and its 3D view."""

from __future__ import annotations

from typing import Any

from app.schemas import StudyConfig
from app.services.learner import StudyLearner
from app.services.runner import RunnerConfig, SessionRunner
from app.services.types import MissionEnd, ViewAnswer
from db import Database, records
from db import learning as store
from models import QueryPolicy
from sim.records import MissionConfig
from sim.site import generate_site


def study_config(study: dict[str, Any]) -> StudyConfig:
    return StudyConfig.model_validate(study["config"], strict=False)


def build_session(
    database: Database,
    row: dict[str, Any],
    *,
    learner: StudyLearner,
    speed: float | None,
    viser_host: str | None,
    on_answer: ViewAnswer,
    on_end: MissionEnd,
) -> tuple[SessionRunner, Any]:
    """The runner of the session ``row`` (not started) and its viewer.

    Args:
        learner: the session's condition's learner.
        speed: simulated seconds per wall second (None: the study's).
        viser_host: where the session's viser server listens; None for no viewer.
        on_answer: what the view's Submit calls.
        on_end: what the runner calls when its mission ends by itself.

    Returns:
        ``(runner, view)``; ``view`` is a :class:`app.viewer.scene.SessionViewer` or None.
    """
    study = records.get_study(database, row["study_id"])
    config = study_config(study)
    scene_types = tuple(config.scene_types) if config.scene_types else None
    mission_config = MissionConfig(
        seed=int(row["seed"]),
        num_drones=config.num_drones,
        scene_types=scene_types,
        max_duration_s=config.mission_duration_s,
    )
    view = None
    if viser_host is not None:
        from app.viewer.scene import SessionViewer

        site = generate_site(mission_config.seed, scene_types=scene_types)
        view = SessionViewer(
            site, config.num_drones, on_answer, host=viser_host, title=study["name"]
        )
    try:
        runner = SessionRunner(
            database=database,
            session_id=row["id"],
            study_id=row["study_id"],
            mission_config=mission_config,
            runner_config=RunnerConfig(
                speed=config.speed if speed is None else speed,
                query_timeout_s=config.query_timeout_s,
                first_query_after_s=config.first_query_after_s,
                learn=not row["pilot"],
            ),
            learner=learner,
            policy=QueryPolicy(
                threshold=config.query_threshold,
                min_interval_s=config.query_interval_s,
                budget=config.query_budget,
                entry_window_s=config.query_entry_window_s,
                schedule=_yoked_schedule(database, row, config),
            ),
            view=view,
            on_end=on_end,
        )
    except BaseException:
        if view is not None:
            view.close()
        raise
    return runner, view


def _yoked_schedule(
    database: Database, row: dict[str, Any], config: StudyConfig
) -> tuple[float, ...] | None:
    """In a yoked study, when a non-plba session asks: when its plba partner was
    (``None`` before any plba session has ended: then the uncertainty of a plba model
    of the condition's own answers decides, :class:`StudyLearner`'s schedule)."""
    if not config.yoked or row["condition"] == "plba" or "plba" not in config.conditions:
        return None
    return store.yoked_schedule(database, row["study_id"], row["id"])
