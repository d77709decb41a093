"""HTTP hardening as ASGI middleware: security headers on every response, and a limit
on request bodies enforced before anything parses them."""

from __future__ import annotations

import json
from typing import Any

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

PAGE_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; frame-src 'self'; frame-ancestors 'none'; base-uri 'none'; "
    "form-action 'self'; object-src 'none'"
)
"""The console's own pages and API: nothing inline, nothing from elsewhere, not framed."""
VIEW_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' "
    "blob:; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
    "connect-src 'self' data: blob:; worker-src 'self' blob:; frame-ancestors 'self'; "
    "base-uri 'none'; form-action 'none'; object-src 'none'"
)
"""viser's client page (``…/view/``): one self-unpacking inline script that instantiates
WebAssembly, evaluates code and starts blob workers; it still loads and connects to
nothing but the console, and is framed only by the console's own pages."""
DOCS_CSP = "frame-ancestors 'none'; base-uri 'none'; object-src 'none'"
"""FastAPI's /docs and /redoc load their scripts from a CDN."""

_COMMON = [
    (b"referrer-policy", b"no-referrer"),
    (b"x-content-type-options", b"nosniff"),
]


def csp_for(path: str) -> str:
    if path.endswith("/view/") and path.startswith(("/s/", "/w/")):
        return VIEW_CSP
    if path.startswith(("/docs", "/redoc")):
        return DOCS_CSP
    return PAGE_CSP


class SecurityHeaders:
    """Adds Referrer-Policy (links carry tokens), nosniff and a Content-Security-Policy
    fitting the page to every HTTP response."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = [*_COMMON, (b"content-security-policy", csp_for(scope["path"]).encode())]

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                message["headers"] = list(message.get("headers", [])) + [
                    (k, v) for k, v in extra if k not in names
                ]
            await send(message)

        await self.app(scope, receive, send_with_headers)


def _too_large(limit: int) -> str:
    return f"request body too large: the limit is {limit} bytes"


class BodyLimit:
    """Refuses a request body over ``limit`` bytes with 413, before it is parsed.

    A declared ``Content-Length`` over the limit is answered at once (the body is never
    read); a body without one (chunked) is counted as it streams in and refused the
    moment it passes the limit.
    """

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > self.limit:
            await _send_413(send, self.limit)
            return
        received = 0

        async def counting_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.limit:
                    # Raised inside the route's body read: answered as a 413 there.
                    raise HTTPException(status_code=413, detail=_too_large(self.limit))
            return message

        await self.app(scope, counting_receive, send)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", []):
        if name.lower() == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


async def _send_413(send: Send, limit: int) -> None:
    body = json.dumps({"detail": _too_large(limit)}).encode()
    headers: list[Any] = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        (b"connection", b"close"),
    ]
    await send({"type": "http.response.start", "status": 413, "headers": headers})
    await send({"type": "http.response.body", "body": body})
