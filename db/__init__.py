"""SQLite storage of the console: schema, migrations and the functions that read and write it.

``db`` imports none of ``sim``, ``models`` or ``app``.
"""

from db.database import Database, DatabaseError, utc_now
from db.records import NotFound

__all__ = ["Database", "DatabaseError", "NotFound", "utc_now"]
