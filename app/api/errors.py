"""The console's error answers: their bodies and the handlers that send them.

Every error body has a ``detail`` sentence (:class:`app.schemas.Problem`); a 422 also
lists each offending field (:class:`ValidationProblem`). A 405 names in ``Allow``
every method of the path (Starlette names only those of the first route that matched
the path, so ``OPTIONS /api/studies`` said ``Allow: POST`` where GET works too). A
failure the console did not expect is logged with its traceback and answered with a
readable 500 that echoes nothing of it. A :class:`db.NotFound` (an unknown study,
session, query or participant) is a 404 whose ``detail`` names what was not found.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Mount
from starlette.types import Scope

from app.core.logs import redact
from app.schemas import Problem
from db import NotFound

logger = logging.getLogger(__name__)

HTTP_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


class FieldError(BaseModel):
    """One offending input of a 422."""

    field: str
    """Where it is: ``config.speed``, ``query.format``, ``preferred.height`` (the body's
    own fields have no prefix)."""
    message: str
    type: str
    """pydantic's error type (``missing``, ``greater_than_equal``, ``literal_error`` …)."""


class ValidationProblem(Problem):
    """422: the input did not validate; ``detail`` names every offending field."""

    errors: list[FieldError]


def validation_problem(exc: RequestValidationError) -> ValidationProblem:
    """Name every offending field of ``exc`` plainly; never echo a stack trace."""
    errors = [
        FieldError(
            field=".".join(str(p) for p in e["loc"] if p != "body"),
            message=e["msg"],
            type=e["type"],
        )
        for e in exc.errors()
    ]
    fields = ", ".join(e.field for e in errors)
    return ValidationProblem(detail=f"invalid input: {fields}", errors=errors)


def allowed_methods(app: FastAPI, scope: Scope) -> list[str]:
    """Every method some route of ``app`` answers for the path of ``scope`` (mounted
    apps, which match every method, say their own)."""
    routes = [route for route in app.router.routes if not isinstance(route, Mount)]
    return [
        method
        for method in HTTP_METHODS
        if any(route.matches({**scope, "method": method})[0] == Match.FULL for route in routes)
    ]


def install_error_handlers(app: FastAPI) -> None:
    """Answer 422, 405, 404 and unexpected failures as the module docstring says."""

    @app.exception_handler(NotFound)
    async def not_found(request: Request, exc: NotFound) -> JSONResponse:
        return JSONResponse(status_code=404, content=Problem(detail=str(exc)).model_dump())

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(status_code=422, content=validation_problem(exc).model_dump())

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        allowed = allowed_methods(app, request.scope) if exc.status_code == 405 else []
        if allowed:
            headers = {**(exc.headers or {}), "Allow": ", ".join(allowed)}
            exc = StarletteHTTPException(405, exc.detail, headers=headers)
        return await http_exception_handler(request, exc)

    @app.exception_handler(Exception)
    async def server_error(request: Request, exc: Exception) -> JSONResponse:
        # Logged with its traceback here; the browser gets a readable sentence only.
        logger.error("%s %s failed", request.method, redact(request.url.path), exc_info=exc)
        return JSONResponse(
            status_code=500,
            content={"detail": "The console hit an internal error; what was saved is kept."},
        )
