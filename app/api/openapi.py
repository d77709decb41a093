"""The console's OpenAPI document, true about errors and walkable by a stateful client.

FastAPI documents only the success of a route and a 422 body the console never sends.
:func:`install_openapi` replaces ``app.openapi`` with a document that also has, for
every operation, each error it can answer with and that error's real body:

- ``401`` (missing or wrong token; ``WWW-Authenticate: Bearer``) on every route that
  takes the admin or a session token; ``400`` (a body that is not UTF-8 text), ``413``
  and ``422`` on every route with a body; ``422`` on every route with parameters; and
  the route-specific ones (404, 409, 429, 503) in :data:`ROUTE_ERRORS`;
- bodies :class:`app.schemas.Problem` (``{"detail"}``), :class:`ValidationProblem`
  (``{"detail", "errors": [{"field", "message", "type"}]}``) and, for 503,
  :class:`app.schemas.StudyFullProblem`; 429 and 503 carry ``Retry-After``.

It also adds the OpenAPI links of :data:`LINKS`: the ids a response returns (a study's,
a session's, a query's, a participant's) lead to the operations that take them, so a
client reading the document alone, or a stateful fuzzer, can go from creating a study
to answering its session's query. What a route file declares itself is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from fastapi import FastAPI
from pydantic import BaseModel

from app.api.errors import ValidationProblem
from app.schemas import Problem, StudyFullProblem

ROUTE_ERRORS: dict[str, tuple[int, ...]] = {
    "GET /api/studies/{study_id}": (404,),
    "GET /api/studies/{study_id}/export": (404,),
    "POST /api/sessions": (404,),
    # A session route answers 404 to the experimenter naming a session that does not
    # exist (a participant's token for another session is a 401).
    "GET /api/sessions/{session_id}": (404,),
    "POST /api/sessions/{session_id}/start": (404, 409, 503),
    "GET /api/sessions/{session_id}/queries/pending": (404,),
    "POST /api/sessions/{session_id}/queries/{query_id}/answer": (404, 409),
    "POST /api/sessions/{session_id}/finish": (404,),
    "POST /api/sessions/{session_id}/events": (404, 429),
    "GET /api/sessions/{session_id}/debrief": (404,),
    "GET /api/join/{study_id}": (404,),
    "POST /api/join/{study_id}/resume": (404, 429),
    "POST /api/join/{study_id}/consent": (404, 409, 429, 503),
    "PUT /api/admin/studies/{study_id}": (404,),
    "GET /api/admin/studies/{study_id}/overview": (404,),
    "GET /api/admin/studies/{study_id}/learning": (404,),
    "POST /api/admin/participants/{participant_id}/withdraw": (404,),
    "POST /api/admin/studies/{study_id}/pilot": (404,),
    "POST /api/admin/sessions/{session_id}/watch/revoke": (404,),
    "GET /api/admin/sessions/{session_id}/timeline": (404,),
    "GET /api/admin/studies/{study_id}/learning-spread": (404,),
}
"""The errors of each operation (``"METHOD path"``) beyond 400, 401, 413 and 422 (see
:func:`errors_of`): 404 an unknown study, session or participant, 409 a conflict (the
query is not open, the label already has a session, the session to start has ended or
is ending), 429 a client over a rate limit, 503 the console running as many sessions as
it allows (only consent and start: a ``GET`` never starts a mission)."""

_DESCRIPTIONS = {
    400: "the body could not be read: JSON must be UTF-8 text",
    401: "missing or invalid token",
    404: "not found: `detail` names what",
    409: "conflict with the current state: `detail` says which",
    413: "request body larger than `PLBA_MAX_BODY_BYTES`, refused before it was read",
    422: "invalid input: `detail` and `errors` name every offending field",
    429: "too many requests from this address: try again after `Retry-After` seconds",
    503: "the study is full right now: try again after `Retry-After` seconds",
}
_BODIES: dict[int, type[BaseModel]] = {
    400: Problem,
    401: Problem,
    404: Problem,
    409: Problem,
    413: Problem,
    422: ValidationProblem,
    429: Problem,
    503: StudyFullProblem,
}
_RETRY_AFTER = {
    "description": "seconds to wait before trying again",
    "required": True,
    "schema": {"type": "integer", "minimum": 1},
}
_HEADERS: dict[int, dict[str, dict[str, Any]]] = {
    401: {
        "WWW-Authenticate": {
            "description": "the scheme to authenticate with",
            "required": True,
            "schema": {"type": "string", "enum": ["Bearer"]},
        }
    },
    429: {"Retry-After": _RETRY_AFTER},
    503: {"Retry-After": _RETRY_AFTER},
}


@dataclass(frozen=True)
class Link:
    """An OpenAPI link: a response of ``source`` feeds ``target`` (both ``"METHOD path"``).

    ``parameters`` and ``body`` hold runtime expressions (``$response.body#/id``).
    """

    source: str
    status: int
    name: str
    target: str
    parameters: dict[str, str] = field(default_factory=dict)
    body: dict[str, str] | None = None


_SESSION = "/api/sessions/{session_id}"
_SESSION_TARGETS = {
    "GetSession": f"GET {_SESSION}",
    "StartSession": f"POST {_SESSION}/start",
    "GetPendingQuery": f"GET {_SESSION}/queries/pending",
    "AnswerQuery": f"POST {_SESSION}/queries/{{query_id}}/answer",
    "RecordPageEvent": f"POST {_SESSION}/events",
    "FinishSession": f"POST {_SESSION}/finish",
    "GetDebrief": f"GET {_SESSION}/debrief",
    "RevokeWatchLinks": "POST /api/admin/sessions/{session_id}/watch/revoke",
}
_STUDY_TARGETS = {
    "GetStudy": "GET /api/studies/{study_id}",
    "ExportStudy": "GET /api/studies/{study_id}/export",
    "EditStudy": "PUT /api/admin/studies/{study_id}",
    "GetOverview": "GET /api/admin/studies/{study_id}/overview",
    "GetLearning": "GET /api/admin/studies/{study_id}/learning",
    "StartPilot": "POST /api/admin/studies/{study_id}/pilot",
    "ListPilots": "GET /api/admin/studies/{study_id}/pilots",
    "GetStudyIntro": "GET /api/join/{study_id}",
    "Resume": "POST /api/join/{study_id}/resume",
    "Consent": "POST /api/join/{study_id}/consent",
}


def _links_to_sessions(source: str, status: int, session_id: str) -> list[Link]:
    return [
        Link(source, status, name, target, {"session_id": session_id})
        for name, target in _SESSION_TARGETS.items()
    ]


def _links_to_studies(source: str, status: int, study_id: str) -> list[Link]:
    links = [
        Link(source, status, name, target, {"study_id": study_id})
        for name, target in _STUDY_TARGETS.items()
    ]
    create = Link(
        source, status, "CreateSession", "POST /api/sessions", body={"study_id": study_id}
    )
    return [*links, create]


LINKS: tuple[Link, ...] = (
    *_links_to_studies("POST /api/studies", 201, "$response.body#/id"),
    *_links_to_studies("GET /api/studies", 200, "$response.body#/0/id"),
    *_links_to_studies("PUT /api/admin/studies/{study_id}", 200, "$response.body#/id"),
    *_links_to_sessions("POST /api/sessions", 201, "$response.body#/session_id"),
    *_links_to_sessions("POST /api/join/{study_id}/consent", 200, "$response.body#/session_id"),
    *_links_to_sessions("POST /api/join/{study_id}/resume", 200, "$response.body#/session_id"),
    Link(
        f"GET {_SESSION}",
        200,
        "GetStudy",
        "GET /api/studies/{study_id}",
        {"study_id": "$response.body#/study_id"},
    ),
    Link(
        f"GET {_SESSION}/queries/pending",
        200,
        "AnswerQuery",
        f"POST {_SESSION}/queries/{{query_id}}/answer",
        {"session_id": "$response.body#/session_id", "query_id": "$response.body#/query_id"},
    ),
    *_links_to_sessions(
        "GET /api/admin/studies/{study_id}/overview", 200, "$response.body#/sessions/0/session_id"
    ),
    Link(
        "GET /api/admin/studies/{study_id}/overview",
        200,
        "WithdrawParticipant",
        "POST /api/admin/participants/{participant_id}/withdraw",
        {"participant_id": "$response.body#/sessions/0/participant_id"},
    ),
)
"""Which response feeds which operation. A consent that declines returns no session
id, a console without studies an empty list, a study without sessions an overview
without any: a link whose value is missing cannot be followed from that response."""


def errors_of(operation: dict[str, Any], key: str) -> set[int]:
    """The error statuses of the documented ``operation`` named ``key`` (``"METHOD path"``):
    401 where it takes a token (it has a security requirement), 400, 413 and 422 where it
    has a body, 422 where it has parameters, and its :data:`ROUTE_ERRORS`."""
    statuses = set(ROUTE_ERRORS.get(key, ()))
    if operation.get("security"):
        statuses.add(401)
    if "requestBody" in operation:
        statuses |= {400, 413, 422}
    if operation.get("parameters"):
        statuses.add(422)
    return statuses


def _operations(schema: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {
        f"{method.upper()} {path}": operation
        for path, item in schema["paths"].items()
        for method, operation in item.items()
    }


def _ensure_known(keys: set[str]) -> None:
    named = set(ROUTE_ERRORS) | {link.source for link in LINKS} | {link.target for link in LINKS}
    unknown = sorted(named - keys)
    if unknown:
        raise ValueError(f"ROUTE_ERRORS or LINKS name operations the app lacks: {unknown}")


def _error_response(status: int, existing: dict[str, Any] | None) -> dict[str, Any]:
    """The documented response of an error ``status``; a body a route file declared
    itself (other than FastAPI's default 422) is kept."""
    response = dict(existing or {})
    content = response.get("content", {}).get("application/json", {})
    if status == 422 or "schema" not in content:
        ref = f"#/components/schemas/{_BODIES[status].__name__}"
        response["content"] = {"application/json": {"schema": {"$ref": ref}}}
    if not response.get("description") or status == 422:
        response["description"] = _DESCRIPTIONS[status]
    if status in _HEADERS:
        response["headers"] = {**_HEADERS[status], **response.get("headers", {})}
    return response


BEARER = (
    "`Authorization: Bearer <token>`: the admin token (experimenter routes, and the session "
    "routes of any session) or a session's own token (the routes of that session only)."
)


def _add_components(schema: dict[str, Any]) -> None:
    components = schema.setdefault("components", {})
    for scheme in components.get("securitySchemes", {}).values():
        scheme.setdefault("description", BEARER)
    schemas = components.setdefault("schemas", {})
    for model in dict.fromkeys(_BODIES.values()):
        generated = model.model_json_schema(ref_template="#/components/schemas/{model}")
        schemas.update(generated.pop("$defs", {}))
        schemas[model.__name__] = generated
    # FastAPI's own 422 bodies: nothing of the console sends them.
    for unused in ("HTTPValidationError", "ValidationError"):
        schemas.pop(unused, None)


def _add_links(schema: dict[str, Any], operation_ids: dict[str, str]) -> None:
    for link in LINKS:
        method, path = link.source.split(" ", 1)
        response = schema["paths"][path][method.lower()]["responses"][str(link.status)]
        definition: dict[str, Any] = {"operationId": operation_ids[link.target]}
        if link.parameters:
            definition["parameters"] = dict(link.parameters)
        if link.body is not None:
            definition["requestBody"] = dict(link.body)
        response.setdefault("links", {})[link.name] = definition


def build_openapi(base: dict[str, Any]) -> dict[str, Any]:
    """``base`` (FastAPI's document of the console) with every error and link added."""
    operations = _operations(base)
    _ensure_known(set(operations))
    for key, operation in operations.items():
        responses = operation.setdefault("responses", {})
        for status in sorted(errors_of(operation, key)):
            responses[str(status)] = _error_response(status, responses.get(str(status)))
    _add_components(base)
    _add_links(base, {key: op["operationId"] for key, op in operations.items()})
    return base


def install_openapi(app: FastAPI) -> None:
    """Serve :func:`build_openapi`'s document at ``/openapi.json`` (built once)."""
    default = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = build_openapi(default())
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
