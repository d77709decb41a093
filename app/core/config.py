"""The console's settings, read from ``PLBA_*`` environment variables."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

MIN_ADMIN_TOKEN_LENGTH = 32
"""Shortest admin token accepted (a generated one has 43 characters)."""


class Settings(BaseSettings):
    """Every setting of a running console.

    Attributes:
        host: interface uvicorn binds (``PLBA_HOST``).
        port: port uvicorn binds (``PLBA_PORT``).
        db_path: the SQLite file (``PLBA_DB_PATH``).
        admin_token: the experimenter token (``PLBA_ADMIN_TOKEN``); when unset one is
            generated at first start and stored beside the database.
        public_url: base URL put in participant links (``PLBA_PUBLIC_URL``); defaults
            to ``http://{host}:{port}``.
        seed_demo: create the demo study at start when it does not exist.
        viser_host: interface the per-session viser servers bind (never public) when
            sessions run in this process; a session on Ray binds 127.0.0.1 on a local Ray
            and its node's own address on a cluster.
        max_body_bytes: largest request body accepted (``PLBA_MAX_BODY_BYTES``); a
            larger one is refused with 413 before it is read.
        watch_link_ttl_s: how long a read-only watch link works after it was issued.
        label_resume_per_hour: label-only resume attempts a client may make per hour.
        max_running_sessions: missions (with their viser servers) that may run at once
            (``PLBA_MAX_RUNNING_SESSIONS``); a participant arriving when as many run is
            told the study is full and to try again in a few minutes. Pilot sessions
            count towards it but are never refused.
        idle_pause_s: a running session whose page has not polled and whose 3D view has
            had no client for this long is paused (``PLBA_IDLE_PAUSE_S``): its mission
            thread and viser server are released; it resumes when the participant
            returns.
        consent_per_hour: consent answers (agree or decline) a client may send per hour.
        events_per_minute: page events a client may send per minute.
        trust_forwarded_for: identify a client by the last ``X-Forwarded-For`` address
            (set this only behind a reverse proxy that sets that header); otherwise by
            the address of the connection.
        executor: where sessions run (``PLBA_EXECUTOR``): ``ray``, each session's
            mission and viser server in a Ray actor (:mod:`app.services.ray_sessions`);
            ``inprocess``, each in a thread of the console's process.
        ray_address: the Ray cluster to join (``PLBA_RAY_ADDRESS``, e.g.
            ``10.0.0.5:6379`` or ``auto``); empty: the console starts a local Ray on this
            machine's cores at start and stops it at exit.
        ray_sessions_per_worker: sessions one Ray worker process hosts at most
            (``PLBA_RAY_SESSIONS_PER_WORKER``, 8): 1 gives each session a process (and
            an interpreter) of its own; more share one process's imports and Ray's
            per-process cost, and its interpreter (at 24 sessions on a 2-core machine
            8 took 14 % less CPU than 4, and 12 at 32 sessions held one interpreter
            past what it can run: README, "Running a large study").
        viewer: whether each running session has its 3D view (``PLBA_VIEWER``, true): false
            runs the sessions without a viser server, for headless API clients and
            simulated participants; the participant's page then shows the status and the
            questions only, and ``/s/<token>/view`` refuses its websocket.
        ray_session_resources: Ray custom resources each session worker requests
            (``PLBA_RAY_SESSION_RESOURCES``, a JSON object of positive numbers, e.g.
            ``{"sessions": 1}``; empty: none): Ray places the workers only on nodes that
            have them, so an operator pins sessions to the machines started with
            ``ray start --resources '{"sessions": 8}'`` (8 workers at most on each).
    """

    model_config = SettingsConfigDict(env_prefix="PLBA_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=1, le=65535)
    db_path: Path = Path("var/plba.sqlite")
    admin_token: str | None = None
    public_url: str | None = None
    seed_demo: bool = True
    viser_host: str = "127.0.0.1"
    torch_threads: int = Field(default=1, ge=1)
    max_body_bytes: int = Field(default=64 * 1024, ge=1024, le=64 * 1024 * 1024)
    watch_link_ttl_s: float = Field(default=4 * 3600.0, gt=0.0)
    label_resume_per_hour: int = Field(default=10, ge=1)
    max_running_sessions: int = Field(default=8, ge=1, le=1000)
    idle_pause_s: float = Field(default=300.0, gt=0.0)
    consent_per_hour: int = Field(default=60, ge=1)
    events_per_minute: int = Field(default=120, ge=1)
    trust_forwarded_for: bool = False
    viewer: bool = True
    executor: Literal["ray", "inprocess"] = "ray"
    ray_address: str = ""
    ray_sessions_per_worker: int = Field(default=8, ge=1, le=64)
    ray_session_resources: Annotated[dict[str, float], NoDecode] = Field(default_factory=dict)

    @field_validator("admin_token")
    @classmethod
    def _long_enough(cls, token: str | None) -> str | None:
        if token is not None and len(token) < MIN_ADMIN_TOKEN_LENGTH:
            raise ValueError(
                f"PLBA_ADMIN_TOKEN must be at least {MIN_ADMIN_TOKEN_LENGTH} characters "
                f"(it has {len(token)}); make one with "
                "python -c 'import secrets; print(secrets.token_urlsafe(32))', "
                "or unset it to have one generated"
            )
        return token

    @field_validator("ray_session_resources", mode="before")
    @classmethod
    def _resources(cls, value: Any) -> dict[str, float]:
        return session_resources(value, name="PLBA_RAY_SESSION_RESOURCES")

    @property
    def base_url(self) -> str:
        return (self.public_url or f"http://{self.host}:{self.port}").rstrip("/")

    @property
    def internal_url(self) -> str:
        """Where this process answers on the machine itself (loopback when it listens on
        every interface): pilot bots use it, never the public URL."""
        host = {"0.0.0.0": "127.0.0.1", "": "127.0.0.1", "::": "[::1]"}.get(self.host, self.host)
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    @property
    def secure_cookies(self) -> bool:
        """Cookies are ``Secure`` when participants reach the console over https."""
        return self.base_url.lower().startswith("https://")

    @property
    def admin_token_path(self) -> Path:
        return self.db_path.parent / "admin_token"


RAY_BUILTIN_RESOURCES = frozenset({"CPU", "GPU", "memory", "object_store_memory"})
"""Resources Ray reserves (an actor asks for them by ``num_cpus`` and the like)."""


def session_resources(value: Any, *, name: str = "session_resources") -> dict[str, float]:
    """Ray custom resources a session worker requests, checked: a mapping (or its JSON
    text; an empty text is none) of custom resource names to positive finite numbers.

    Raises:
        ValueError: naming ``name``, when it is not such a mapping.
    """
    if isinstance(value, str):
        if not value.strip():
            return {}
        try:
            value = json.loads(value)
        except json.JSONDecodeError as exc:
            raise ValueError(
                f"{name} must be a JSON object of Ray resources, e.g. "
                f"'{{\"sessions\": 1}}'; it is not JSON ({exc.msg} at character {exc.pos}): "
                f"{value!r}"
            ) from None
    if not isinstance(value, dict):
        raise ValueError(
            f"{name} must be an object of Ray resource names and amounts, got {value!r}"
        )
    checked: dict[str, float] = {}
    for resource, amount in value.items():
        if not isinstance(resource, str) or not resource:
            raise ValueError(f"{name} has a resource name that is not a text: {resource!r}")
        if resource in RAY_BUILTIN_RESOURCES:
            raise ValueError(
                f"{name} names {resource!r}, one of Ray's own resources; name a custom "
                "resource of the session nodes (e.g. 'sessions')"
            )
        if isinstance(amount, bool) or not isinstance(amount, int | float):
            raise ValueError(f"{name}[{resource!r}] must be a number, got {amount!r}")
        if not math.isfinite(amount) or amount <= 0:
            raise ValueError(f"{name}[{resource!r}] must be a positive number, got {amount!r}")
        checked[resource] = float(amount)
    return checked
