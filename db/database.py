"""The SQLite database: connection, migrations and transactions.

All writes in the project go through this package. One :class:`Database` wraps
one connection shared by every thread of the process; a re-entrant lock
serialises access so that each :meth:`Database.transaction` block is atomic.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from typing import Any

import sqlite_utils

logger = logging.getLogger(__name__)

SCHEMA_VERSION_TABLE = "schema_migrations"


class DatabaseError(RuntimeError):
    """A database operation a caller can act on failed."""


def utc_now() -> str:
    """The current UTC time as an ISO 8601 string with microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _migrations() -> list[tuple[int, str, str]]:
    """The bundled migrations as ``(version, name, sql)``, oldest first."""
    found = []
    for entry in resources.files("db.migrations").iterdir():
        name = entry.name
        if name.endswith(".sql") and name[:4].isdigit():
            found.append((int(name[:4]), name, entry.read_text(encoding="utf-8")))
    return sorted(found)


class Database:
    """The project's SQLite database (WAL, foreign keys on, synchronous FULL).

    Args:
        path: the database file, or ``":memory:"`` for a throw-away database.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = str(path)
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        conn = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        # FULL: a commit acknowledged to a client survives a crash of the process or host.
        conn.execute("PRAGMA synchronous=FULL")
        conn.execute("PRAGMA foreign_keys=ON")
        conn.execute("PRAGMA busy_timeout=5000")
        self._conn = conn
        self.db = sqlite_utils.Database(conn)
        self._lock = threading.RLock()

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    @contextmanager
    def transaction(self, *, immediate: bool = False) -> Iterator[sqlite_utils.Database]:
        """One atomic unit of work: committed on success, rolled back on any error.

        Args:
            immediate: take SQLite's write lock when the transaction begins
                (``BEGIN IMMEDIATE``) rather than at its first write, so that what it
                reads cannot change before it writes, in this process or any other
                sharing the file. A block nested in an open transaction is a
                savepoint of it and keeps the outer transaction's lock.
        """
        with self._lock:
            if not immediate or self._conn.in_transaction:
                with self.db.atomic():
                    yield self.db
                return
            # Waits up to busy_timeout for another connection's write lock.
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                yield self.db
            except BaseException:
                if self._conn.in_transaction:
                    self._conn.execute("ROLLBACK")
                raise
            try:
                self._conn.execute("COMMIT")
            except BaseException:
                if self._conn.in_transaction:
                    self._conn.execute("ROLLBACK")
                raise

    @contextmanager
    def reading(self) -> Iterator[sqlite_utils.Database]:
        """Serialised read access."""
        with self._lock:
            yield self.db

    def migrate(self) -> int:
        """Apply every bundled migration not yet applied; returns the schema version."""
        with self._lock:
            self._conn.execute(
                f"CREATE TABLE IF NOT EXISTS {SCHEMA_VERSION_TABLE} "
                "(version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)"
            )
            applied = {
                int(row[0])
                for row in self._conn.execute(f"SELECT version FROM {SCHEMA_VERSION_TABLE}")
            }
            version = max(applied, default=0)
            for number, name, sql in _migrations():
                if number in applied:
                    continue
                logger.info("applying migration %s", name)
                # executescript commits implicitly, so the migration and its record
                # are wrapped in one explicit transaction inside the script.
                self._conn.executescript(
                    "BEGIN;\n"
                    + sql
                    + f"\nINSERT INTO {SCHEMA_VERSION_TABLE} (version, name, applied_at) "
                    + f"VALUES ({number}, '{name}', '{utc_now()}');\nCOMMIT;"
                )
                version = number
            return version

    def query(
        self, sql: str, params: tuple[Any, ...] | dict[str, Any] = ()
    ) -> list[dict[str, Any]]:
        """Rows of a read-only SQL query as dictionaries."""
        with self._lock:
            return list(self.db.query(sql, params))

    def table_names(self) -> list[str]:
        with self._lock:
            return [t for t in self.db.table_names() if t != SCHEMA_VERSION_TABLE]
