"""Row ids: a short prefix naming the table and 64 random bits (``s_3f9a…``)."""

from __future__ import annotations

import secrets


def new_id(prefix: str) -> str:
    """A new id ``<prefix>_<16 hex digits>`` (``st`` study, ``s`` session, ``p``
    participant, ``q`` query, ``pilot`` pilot run)."""
    return f"{prefix}_{secrets.token_hex(8)}"
