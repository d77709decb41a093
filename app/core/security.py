"""Tokens: generation, hashing and constant-time comparison."""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import secrets
from pathlib import Path

from app.core.config import MIN_ADMIN_TOKEN_LENGTH

logger = logging.getLogger(__name__)


def new_token() -> str:
    """An unguessable URL-safe token (256 bits)."""
    return secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """The SHA-256 hex digest under which a session token is stored."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def tokens_equal(a: str, b: str) -> bool:
    return hmac.compare_digest(a.encode("utf-8"), b.encode("utf-8"))


def load_admin_token(configured: str | None, path: Path) -> tuple[str, bool]:
    """The admin token: the configured one, else the stored one, else a new one stored.

    Returns:
        ``(token, generated)``: ``generated`` is True when it was made just now.

    Raises:
        ValueError: the configured or stored token is shorter than 32 characters.
    """
    if configured:
        if len(configured) < MIN_ADMIN_TOKEN_LENGTH:
            raise ValueError(
                f"the admin token must be at least {MIN_ADMIN_TOKEN_LENGTH} characters"
            )
        return configured, False
    if path.exists():
        stored = path.read_text(encoding="utf-8").strip()
        if stored:
            if len(stored) < MIN_ADMIN_TOKEN_LENGTH:
                raise ValueError(
                    f"the admin token in {path} is shorter than {MIN_ADMIN_TOKEN_LENGTH} "
                    "characters: delete the file to have a new one generated"
                )
            return stored, False
    token = new_token()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        handle.write(token + "\n")
    logger.info("generated an admin token at %s", path)
    return token, True
