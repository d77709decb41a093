"""Building one session's mission and its 3D view, and what the console builds them from.

:class:`Services` is what the composition root (:func:`app.main.create_app`) takes:
the learner factory (a condition's model preset), the mission factory and the viewer
factory, and where sessions run (``executor``: None runs each in a thread of this
process; :class:`app.services.ray_sessions.RaySessions` runs each in a Ray actor);
:data:`CONSOLE` are the console's own, :data:`HEADLESS` the same without a 3D view. A
test hands in a tiny model preset or a mission of its own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from app.schemas import StudyConfig
from app.services.learner import StudyLearner
from app.services.runner import RunnerConfig, SessionPlan, SessionRunner, read_history
from app.services.sink import DatabaseSink
from app.services.types import LiveMission, LiveView, LocalView, MissionEnd, SessionView
from db import Database, records
from db import live_loop as store
from db import mission_state as saved_missions
from models import QueryPolicy
from sim.records import MissionConfig
from sim.site_cache import shared_site


def study_config(study: dict[str, Any]) -> StudyConfig:
    return StudyConfig.model_validate(study["config"], strict=False)


LearnerFactory = Callable[[Database, str, str, StudyConfig], StudyLearner]
"""Builds the learner of ``(database, study_id, condition, study config)`` (not loaded)."""


def console_learner(
    database: Database, study_id: str, condition: str, config: StudyConfig
) -> StudyLearner:
    """The console's learner of a study condition (its model preset)."""
    return StudyLearner(
        database,
        study_id,
        condition,
        yoked=config.yoked,
        prior_study_id=config.prior_study_id,
    )


class ViewerFactory(Protocol):
    """Builds a session's 3D view of ``mission``'s site, listening on ``host``."""

    def __call__(
        self,
        mission: MissionConfig,
        *,
        title: str,
        host: str,
    ) -> LocalView: ...


def session_viewer(mission: MissionConfig, *, title: str, host: str) -> LocalView:
    """The console's 3D view: a :class:`app.viewer.scene.SessionViewer` of the site."""
    from app.viewer.scene import SessionViewer  # viser is loaded only with a viewer

    site = shared_site(mission.seed, scene_types=mission.scene_types, size_m=mission.size_m).site
    return SessionViewer(site, mission.num_drones, host=host, title=title)


class MissionFactory(Protocol):
    """Builds (does not start) the mission of the session ``row``."""

    def __call__(
        self,
        database: Database,
        row: dict[str, Any],
        config: StudyConfig,
        *,
        mission: MissionConfig,
        learner: StudyLearner,
        speed: float | None,
        view: SessionView | None,
        on_end: MissionEnd,
    ) -> LiveMission: ...


def session_runner(
    database: Database,
    row: dict[str, Any],
    config: StudyConfig,
    *,
    mission: MissionConfig,
    learner: StudyLearner,
    speed: float | None,
    view: SessionView | None,
    on_end: MissionEnd,
) -> LiveMission:
    """The console's mission in this process: a :class:`SessionRunner` with the study's
    query policy, writing to the database.

    Args:
        learner: the session's condition's learner.
        speed: simulated seconds per wall second (None: the study's).
        view: the session's 3D view, or None.
        on_end: what the runner calls when its mission ends by itself.
    """
    session_id = str(row["id"])
    return SessionRunner(
        sink=DatabaseSink(database, session_id, str(row["study_id"]), learner),
        session_id=session_id,
        mission_config=mission,
        runner_config=runner_config(row, config, speed, with_view=view is not None),
        preference=learner.for_session(session_id),
        policy=QueryPolicy(**policy_settings(database, row, config)),
        saved=saved_missions.load(database, session_id),
        history=lambda: read_history(database, session_id),
        view=view,
        on_end=on_end,
    )


def runner_config(
    row: dict[str, Any], config: StudyConfig, speed: float | None, *, with_view: bool
) -> RunnerConfig:
    """How the session ``row`` runs at ``speed`` (None: the study's); ``with_view``: it
    has a 3D view, whose page must say it shows the scene before the first question."""
    return RunnerConfig(
        speed=config.speed if speed is None else speed,
        query_timeout_s=config.query_timeout_s,
        first_query_after_s=config.first_query_after_s,
        learn=not row["pilot"],
        wait_for_view=with_view,
        answer_hold_min_s=config.answer_hold_min_s,
    )


def policy_settings(database: Database, row: dict[str, Any], config: StudyConfig) -> dict[str, Any]:
    """The keyword arguments of the session ``row``'s :class:`models.QueryPolicy` (plain
    data: a session worker builds its policy from them)."""
    return {
        "threshold": config.query_threshold,
        "min_interval_s": config.query_interval_s,
        "budget": config.query_budget,
        "entry_window_s": config.query_entry_window_s,
        "schedule": _yoked_schedule(database, row, config),
    }


class SessionExecutor(Protocol):
    """Runs sessions somewhere other than this process's threads (on Ray,
    :class:`app.services.ray_sessions.RaySessions`): each session's mission and view
    together, seen here through the :class:`LiveMission` and :class:`LiveView`
    protocols."""

    def build(
        self,
        database: Database,
        plan: SessionPlan,
        *,
        learner: StudyLearner,
        with_view: bool,
        on_end: MissionEnd,
    ) -> tuple[LiveMission, LiveView | None]:
        """The session's mission (not started) and its view (None without one)."""
        ...

    def close(self) -> None:
        """Release what runs the sessions (their missions were stopped first)."""
        ...


@dataclass(frozen=True)
class Services:
    """What the console builds each session from.

    Attributes:
        learner: builds a condition's learner (its model preset).
        mission: builds a session's mission.
        viewer: builds a session's 3D view; None for none (REST only).
        executor: runs each session's mission and view elsewhere (on Ray) instead of
            ``mission`` and ``viewer`` in this process (which then only says whether a
            session has a view); None: in this process.
    """

    learner: LearnerFactory = console_learner
    mission: MissionFactory = session_runner
    viewer: ViewerFactory | None = session_viewer
    executor: SessionExecutor | None = None


CONSOLE = Services()
"""The console's own services."""
HEADLESS = Services(viewer=None)
"""The console's services without a 3D view (tests of REST alone, the link printer)."""


def mission_config(row: dict[str, Any], config: StudyConfig) -> MissionConfig:
    """The mission of the session ``row`` in a study configured as ``config``."""
    return MissionConfig(
        seed=int(row["seed"]),
        num_drones=config.num_drones,
        scene_types=tuple(config.scene_types) if config.scene_types else None,
        max_duration_s=config.mission_duration_s,
        answer_hold_min_s=config.answer_hold_min_s,
        query_gap_after_answer_s=config.query_gap_after_answer_s,
    )


def warm_site(database: Database, row: dict[str, Any]) -> None:
    """Build the site of the session ``row`` into the shared cache
    (:func:`sim.site_cache.shared_site`) now, so that starting its mission under the
    live runs' lock only looks it up; a no-op when it is cached already."""
    mission = mission_config(row, study_config(records.get_study(database, row["study_id"])))
    shared_site(mission.seed, scene_types=mission.scene_types, size_m=mission.size_m)


def build_session(
    database: Database,
    row: dict[str, Any],
    *,
    services: Services,
    learner: StudyLearner,
    speed: float | None,
    viser_host: str,
    on_end: MissionEnd,
) -> tuple[LiveMission, LiveView | None]:
    """The mission of the session ``row`` (not started) and its view.

    Args:
        services: what to build them with (no view when ``services.viewer`` is None).
        learner: the session's condition's learner.
        speed: simulated seconds per wall second (None: the study's).
        viser_host: where the session's viser server listens.
        on_end: what the mission calls when it ends by itself.
    """
    study = records.get_study(database, row["study_id"])
    config = study_config(study)
    mission = mission_config(row, config)
    if services.executor is not None:
        plan = SessionPlan(
            session_id=str(row["id"]),
            study_id=str(row["study_id"]),
            title=str(study["name"]),
            mission=mission,
            runner=runner_config(row, config, speed, with_view=services.viewer is not None),
            policy=policy_settings(database, row, config),
        )
        return services.executor.build(
            database,
            plan,
            learner=learner,
            with_view=services.viewer is not None,
            on_end=on_end,
        )
    view = None
    if services.viewer is not None:
        view = services.viewer(mission, title=study["name"], host=viser_host)
    try:
        runner = services.mission(
            database,
            row,
            config,
            mission=mission,
            learner=learner,
            speed=speed,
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
