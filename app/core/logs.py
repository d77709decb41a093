"""Keeping secrets out of the logs: session tokens and watch keys are path segments
(``/s/<token>``, ``/w/<key>``), which uvicorn's access log would otherwise record."""

from __future__ import annotations

import logging
import re

_SECRET_SEGMENT = re.compile(r"(/[sw]/)[^/\s?#\"']+")
_LOGGERS = ("uvicorn.access", "uvicorn.error", "uvicorn")


def redact(text: str) -> str:
    """``text`` with the token of every ``/s/…`` and the key of every ``/w/…`` hidden."""
    return _SECRET_SEGMENT.sub(r"\1…", text)


class RedactTokens(logging.Filter):
    """A logging filter that redacts tokens in a record's message and arguments."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {
                k: redact(v) if isinstance(v, str) else v for k, v in record.args.items()
            }
        return True


def install_redaction() -> None:
    """Add :class:`RedactTokens` to uvicorn's loggers (once)."""
    for name in _LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactTokens) for f in logger.filters):
            logger.addFilter(RedactTokens())
