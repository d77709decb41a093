"""The types shared by the session services, the mission runner and the 3D view.

The runner raises a :class:`PendingQuery` and shows it in a :class:`SessionView` (it is
answered over REST, never in the view); a mission that ends by itself calls its
:data:`MissionEnd`. The live runs (:mod:`app.services.live`) hold each session's
:class:`LiveMission` and :class:`LiveView`. None of these modules imports another for
them.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

from sim.behaviour import Behaviour
from sim.protocols import GuidanceQuery
from sim.records import SwarmSnapshot

MissionEnded = Literal["mission_complete", "aborted"]
"""How a mission that ended by itself left its session."""

MissionEnd = Callable[[str, MissionEnded], None]
"""What a runner calls with ``(session_id, state)`` when its mission ends by itself."""


class MissionStopping(Exception):
    """The mission stops while it waits for something it will not get now (a session
    worker's request to the console): the runner ends it as stopped, not failed."""


@dataclass
class PendingQuery:
    """A raised query waiting for its answer (its deadline is stored with the query)."""

    query_id: str
    query: GuidanceQuery
    answered: threading.Event = field(default_factory=threading.Event)
    preferred: Behaviour | None = None


ViewFrame = tuple[float, SwarmSnapshot]
"""A pose update for the 3D view and the wall time it belongs to (``time.monotonic()``)."""


class SessionView(Protocol):
    """What the runner needs of the session's 3D view."""

    def update(self, frames: Sequence[ViewFrame]) -> None:
        """Draw each frame at its wall time (at once when that has passed); returns at
        once."""
        ...

    def show_prompt(self, query: PendingQuery) -> None: ...
    def clear_prompt(self) -> None: ...
    def show_ghost(self, query_id: str, preferred: Behaviour) -> bool: ...
    def notify(self, title: str, body: str) -> None: ...


class LiveView(Protocol):
    """A session's 3D view as the console holds it: where it listens, what the console
    draws in it (an answer's ratings, a previewed choice), and its end."""

    @property
    def address(self) -> tuple[str, int] | None:
        """``(host, port)`` of its viser server (None while it is not listening yet)."""
        ...

    def show_ghost(self, query_id: str, preferred: Behaviour) -> bool: ...
    def show_ratings(self, ratings: dict[str, int]) -> None: ...
    def close(self) -> None: ...


class LocalView(SessionView, LiveView, Protocol):
    """A session's 3D view in this process: the runner draws in it, the console holds it
    (:class:`app.viewer.scene.SessionViewer`)."""


class LiveMission(Protocol):
    """A session's running mission as the console drives it
    (:class:`app.services.runner.SessionRunner`)."""

    session_id: str
    sim_time_s: float
    progress: float
    scene: str | None
    behaviour: Behaviour | None
    notice: str | None
    awaiting_view: bool
    """No question comes before the participant's page says its 3D view shows the
    scene (:meth:`view_shown`)."""

    @property
    def alive(self) -> bool: ...
    def start(self) -> None: ...
    def ready(self, timeout_s: float) -> bool:
        """Wait until the started mission runs and its view (if any) listens; False when
        it did not within ``timeout_s``."""
        ...

    def request_stop(self) -> None: ...
    def stop(self, timeout_s: float = 60.0) -> None: ...
    def submit_answer(self, query_id: str, preferred: Behaviour) -> None:
        """Hand the mission an answer to ``query_id`` that is stored already."""
        ...

    def view_shown(self) -> None:
        """The participant's 3D view shows the scene: questions may come."""
        ...
