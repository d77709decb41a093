"""Serving the pages in ``frontend/``: plain HTML files, no build step."""

from __future__ import annotations

import html
from functools import cache
from pathlib import Path

from fastapi.responses import HTMLResponse

FRONTEND = Path(__file__).resolve().parent.parent / "frontend"


@cache
def _read(name: str) -> str:
    return (FRONTEND / name).read_text(encoding="utf-8")


def page(name: str) -> HTMLResponse:
    """The page ``frontend/<name>`` as it is."""
    return HTMLResponse(_read(name))


def problem_page(title: str, message: str, *, status_code: int) -> HTMLResponse:
    """A readable page saying what went wrong (a wrong link, a server error …)."""
    text = _read("problem.html").replace("{{title}}", html.escape(title))
    return HTMLResponse(text.replace("{{message}}", html.escape(message)), status_code=status_code)
