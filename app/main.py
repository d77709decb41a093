"""The FastAPI application factory: the console's one composition root.

:func:`create_app` wires settings, database, services and routes; what builds each
session's learner, mission and 3D view comes in as :class:`~app.services.launch.Services`
(the console's own by default), so a test can hand it a tiny model preset or a mission
of its own.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import replace
from pathlib import Path

import torch
from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app import __version__
from app.api.errors import install_error_handlers
from app.api.openapi import install_openapi
from app.api.routes import (
    admin,
    health,
    participant,
    sessions,
    studies,
    timeline,
    viewer,
    vocabulary,
)
from app.core.config import Settings
from app.core.http import BodyLimit, SecurityHeaders
from app.core.logs import install_redaction
from app.core.security import load_admin_token
from app.deps import AppState
from app.services.demo import ensure_demo_study
from app.services.launch import CONSOLE, Services
from app.services.manager import SessionManager
from db import Database

logger = logging.getLogger(__name__)

FRONTEND = Path(__file__).resolve().parent.parent / "frontend"


def create_app(
    settings: Settings | None = None,
    *,
    services: Services = CONSOLE,
    with_viewer: bool = True,
) -> FastAPI:
    """Build the console. Nothing is opened until the app's lifespan starts.

    Args:
        settings: the console's settings; read from the environment when None.
        services: the learner, mission and viewer factories of the sessions.
        with_viewer: False drops ``services``' viewer: no viser server per session
            (tests of REST alone), as ``PLBA_VIEWER=false`` does.
    """
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # The learners serve every session's predictions in threads of this process
        # (whichever executor runs the missions); one intra-op thread each keeps many
        # concurrent models from oversubscribing the cores.
        torch.set_num_threads(settings.torch_threads)
        # uvicorn has configured its loggers by now: keep tokens out of its access log.
        install_redaction()
        database = Database(settings.db_path)
        database.migrate()
        admin_token, generated = load_admin_token(settings.admin_token, settings.admin_token_path)
        if generated:
            logger.warning("generated admin token stored in %s", settings.admin_token_path)
        if settings.seed_demo:
            ensure_demo_study(database)
        executor, fits = None, None
        if settings.executor == "ray" and services.executor is None:
            # Sessions run in Ray actors and full refits as Ray tasks: a local Ray on
            # this machine's cores, started here and stopped at exit, or the cluster at
            # PLBA_RAY_ADDRESS.
            from app.services.ray_sessions import RaySessions
            from app.services.refits import RayFits

            executor = RaySessions(
                settings.ray_address,
                settings.ray_sessions_per_worker,
                resources=settings.ray_session_resources,
            )
            fits = RayFits()
        run_with = services if executor is None else replace(services, executor=executor)
        manager = SessionManager(
            database,
            settings,
            services=run_with,
            with_viewer=with_viewer and settings.viewer,
            fit_executor=fits,
        )
        app.state.plba = AppState(
            settings=settings, database=database, manager=manager, admin_token=admin_token
        )
        try:
            yield
        finally:
            # SIGTERM (docker stop) or Ctrl-C: uvicorn has stopped serving. Every running
            # session is paused and its data written, then the Ray this process started
            # is stopped (its raylet, GCS and session workers), even if pausing failed.
            stopped = False
            try:
                stopped = manager.shutdown()
            finally:
                if executor is not None:
                    executor.close()
                if stopped:
                    database.close()

    app = FastAPI(
        title="PLBA Console",
        version=__version__,
        description="Human-in-the-loop console for learning where people want a drone "
        "swarm to behave how (PLBA). Experimenter routes take the admin token, "
        "participant routes the session token, both as `Authorization: Bearer <token>`.",
        lifespan=lifespan,
    )

    install_error_handlers(app)
    for module in (health, vocabulary, studies, sessions, viewer, participant, admin, timeline):
        app.include_router(module.router)
    app.mount("/static", StaticFiles(directory=FRONTEND / "static"), name="static")
    app.mount("/vendor", StaticFiles(directory=FRONTEND / "vendor"), name="vendor")
    install_openapi(app)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_middleware(SecurityHeaders)
    return app
