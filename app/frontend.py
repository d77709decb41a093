"""Serving the pages in ``frontend/``: plain HTML files, no build step."""

from __future__ import annotations

import html
from functools import cache
from pathlib import Path

from fastapi.responses import HTMLResponse

from app.viewer.proxy import client_html

FRONTEND = Path(__file__).resolve().parent.parent / "frontend"


@cache
def _read(name: str) -> str:
    return (FRONTEND / name).read_text(encoding="utf-8")


def page(name: str) -> HTMLResponse:
    """The page ``frontend/<name>`` as it is."""
    return HTMLResponse(_read(name))


def problem_page(
    title: str, message: str, *, status_code: int, retry_after_s: int | None = None
) -> HTMLResponse:
    """A readable page saying what went wrong (a wrong link, a server error …).

    Args:
        retry_after_s: the page reloads itself after this many seconds, and says so in
            a ``Retry-After`` header (a full study); never when None.
    """
    head, headers = "", {}
    if retry_after_s is not None:
        head = f'\n  <meta http-equiv="refresh" content="{int(retry_after_s)}">'
        headers["Retry-After"] = str(int(retry_after_s))
    text = _read("problem.html").replace("{{head}}", head)
    text = text.replace("{{title}}", html.escape(title))
    return HTMLResponse(
        text.replace("{{message}}", html.escape(message)), status_code=status_code, headers=headers
    )


_VIEW_SCRIPT = (
    '<script src="/static/view-a11y.js" defer></script>'
    '<script src="/static/view-participant.js" defer></script>'
)


@cache
def view_html() -> str:
    """viser's client page with the scripts that name its form controls for assistive
    tech and keep a participant's view to what they need (``view-participant.js``)."""
    page_html = client_html()
    head = page_html.find("</head>")
    if head < 0:
        return page_html
    return page_html[:head] + _VIEW_SCRIPT + page_html[head:]
