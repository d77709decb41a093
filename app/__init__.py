"""PLBA Console: the FastAPI service, session manager, viser bridge and bots.

``app`` depends on ``sim``, ``models`` and ``db``; none of them depends on ``app``.
"""

__version__ = "0.1.0"
