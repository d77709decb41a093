"""The console's settings, read from ``PLBA_*`` environment variables."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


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
        viser_host: interface the per-session viser servers bind (never public).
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

    @property
    def base_url(self) -> str:
        return (self.public_url or f"http://{self.host}:{self.port}").rstrip("/")

    @property
    def admin_token_path(self) -> Path:
        return self.db_path.parent / "admin_token"
