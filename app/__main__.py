"""``python -m app``: start the console (what ``make run`` does)."""

from __future__ import annotations

import argparse
import logging
import sys

import uvicorn
from pydantic import ValidationError

from app.core.config import Settings
from app.core.security import load_admin_token
from app.main import create_app
from app.services.demo import ensure_demo_study
from db import Database
from db.records import get_study

KEEP_ALIVE_S = 120
"""Seconds the console keeps an idle HTTP connection open: longer than a client keeps
its own (httpx's 5 s), so that the client closes it first."""


def _participant_link(settings: Settings, database: Database, study_id: str) -> str:
    """A fresh session of the demo study, so the first link printed just works. It is
    marked a demo session (``sessions.demo``): the export leaves it out unless asked."""
    from app.services.sessions import Sessions

    _, token = Sessions(database).create(study_id, "demo", demo=True)
    return f"{settings.base_url}/s/{token}"


def demo_lines(settings: Settings, database: Database) -> list[str]:
    """What the start prints about the demo study: with ``seed_demo`` (``PLBA_SEED_DEMO``,
    true by default) the demo study, made when missing, its consent link and a
    participant link into a new demo session; without it nothing is created and no
    link is printed."""
    if not settings.seed_demo:
        return ["No demo study (PLBA_SEED_DEMO=false): create a study on the dashboard."]
    study_id = ensure_demo_study(database)
    link = _participant_link(settings, database, study_id)
    study = get_study(database, study_id)
    return [
        f"Demo study: {study['name']} ({study_id})",
        f"Study link (consent first): {settings.base_url}/join/{study_id}",
        f"Participant link (straight into a demo session): {link}",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description="Start the PLBA Console.")
    parser.add_argument("--log-level", default="info")
    args = parser.parse_args()
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    try:
        settings = Settings()
        admin_token, generated = load_admin_token(settings.admin_token, settings.admin_token_path)
    except (ValidationError, ValueError) as exc:
        messages = [str(e["msg"]) for e in exc.errors()] if isinstance(exc, ValidationError) else []
        print(f"PLBA Console cannot start: {'; '.join(messages) or exc}", file=sys.stderr)
        sys.exit(2)
    database = Database(settings.db_path)
    database.migrate()
    lines = demo_lines(settings, database)
    database.close()
    print(f"PLBA Console on {settings.base_url}  (API docs: {settings.base_url}/docs)")
    for line in lines:
        print(line)
    print(f"Experimenter dashboard: {settings.base_url}/admin")
    if generated:
        # Shown this once; later starts read it from the file and do not print it.
        print(f"Admin token (generated now, stored in {settings.admin_token_path}): {admin_token}")
    else:
        source = "PLBA_ADMIN_TOKEN" if settings.admin_token else str(settings.admin_token_path)
        print(f"Admin token: the one in {source}")
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        workers=1,
        # The client address is the connection's; X-Forwarded-For counts only when
        # PLBA_TRUST_FORWARDED_FOR says so (app.core.ratelimit.client_key).
        proxy_headers=False,
        # The 3D view's frames are binary poses that deflate shrinks little; compressing
        # them cost a fifth of the event loop's time at 16 sessions.
        ws_per_message_deflate=False,
        # An idle connection is kept longer than its client keeps it: uvicorn's default
        # (5 s) equals httpx's idle expiry, and a request sent on a reused connection as
        # the server closes it fails with no response (seen as "Server disconnected" in
        # 2 of 1231 polls at 42 sessions).
        timeout_keep_alive=KEEP_ALIVE_S,
        log_level=args.log_level.lower(),
    )


if __name__ == "__main__":
    main()
