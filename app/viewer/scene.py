"""A session's 3D view: its own viser server on 127.0.0.1, drawn from the sim's site.

The server is never public: FastAPI serves the viser client page under the
session's URL and proxies the websocket here (:mod:`app.viewer.proxy`).
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
from pydantic import ValidationError

from app.schemas import AnswerCreate
from app.services.types import PendingQuery
from app.viewer.overlays import SwarmOverlays
from app.viewer.site_drawing import GRID_CELL_M, draw_site
from app.viewer.swarm import SwarmMarkers
from app.vocabulary import RATING_LABELS, vocabulary
from sim.behaviour import BEHAVIOUR_TERMS, BEHAVIOURS, FORMATION_PROTOTYPES, Behaviour
from sim.records import SwarmSnapshot
from sim.site import Site

logger = logging.getLogger(__name__)

AnswerHandler = Callable[[str, dict[str, int], Behaviour], str | None]
"""Called with (query_id, ratings, preferred); returns an error message or None."""

_FORMATION_LABELS = {p.name: p.label for p in FORMATION_PROTOTYPES}


@dataclass(frozen=True)
class PromptSlider:
    """One slider of the prompt: its key in the answer, label, range and step (whole
    numbers for a rating, which viser then reports as an int)."""

    key: str
    label: str
    low: float
    high: float
    step: float


def prompt_sliders() -> tuple[list[PromptSlider], list[PromptSlider]]:
    """The prompt's rating sliders and behaviour sliders, from the console's vocabulary
    (the words and ranges the browser's forms read from ``GET /api/vocabulary``)."""
    scale = vocabulary().ratings
    ratings = [PromptSlider(r.name, r.label, scale.low, scale.high, 1) for r in scale.items]
    behaviours = [PromptSlider(t.name, t.field_label, t.low, t.high, t.step) for t in BEHAVIOURS]
    return ratings, behaviours


def validated_answer(
    ratings: dict[str, Any], preferred: dict[str, Any]
) -> tuple[dict[str, int], Behaviour] | str:
    """The view's answer checked by the REST route's model (:class:`AnswerCreate`).

    viser does not clamp what a client sends for a slider, so the values are checked
    here exactly as a REST answer is.

    Returns:
        ``(ratings, preferred)``, or a sentence naming every control out of range.
    """
    try:
        body = AnswerCreate.model_validate({"ratings": ratings, "preferred": preferred})
    except ValidationError as exc:
        problems = []
        for error in exc.errors():
            group, name = (*(str(p) for p in error["loc"]), "", "")[:2]
            if group == "preferred" and name in BEHAVIOUR_TERMS:
                t = BEHAVIOUR_TERMS[name]
                unit = "" if t.unit == "code" else f" {t.unit}"
                problems.append(f"{t.label} must be between {t.low:g} and {t.high:g}{unit}")
            elif group == "ratings" and name in RATING_LABELS:
                scale = vocabulary().ratings
                problems.append(
                    f"{RATING_LABELS[name]} must be a whole number from {scale.low} to {scale.high}"
                )
            else:
                problems.append(f"{'.'.join(str(p) for p in error['loc'])}: {error['msg']}")
        return "Please check: " + "; ".join(dict.fromkeys(problems)) + "."
    return body.ratings.model_dump(), Behaviour.from_dict(body.preferred.model_dump())


PATH_RGB = (255, 205, 60)
"""The planned path's colour (a thin amber line: visible, not dominant)."""
CAMERA_OFFSET_M = np.array([-70.0, -70.0, 60.0])
"""Where a new viewer's camera sits relative to the swarm's centre (world frame, metres)."""


def _on_step(value: float, low: float, high: float, step: float) -> float:
    """``value`` clipped to ``[low, high]`` and rounded to the slider's step."""
    snapped = low + round((float(np.clip(value, low, high)) - low) / step) * step
    return round(min(snapped, high), 6)


def free_port(host: str) -> int:
    """A TCP port on ``host`` that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


class SessionViewer:
    """The viser server of one session and the scene in it.

    Args:
        site: the flood site to draw.
        num_drones: how many drones to draw.
        on_answer: what the prompt's submit button calls.
        host: interface to bind (loopback).
        title: label at the top of the panel.
    """

    def __init__(
        self,
        site: Site,
        num_drones: int,
        on_answer: AnswerHandler,
        *,
        host: str = "127.0.0.1",
        title: str = "PLBA swarm",
    ) -> None:
        self._server = viser.ViserServer(
            host=host, port=free_port(host), label=title, verbose=False
        )
        self.port = int(self._server.get_port())
        # viser's Share button would open a public tunnel to this unauthenticated
        # server; hide it (the relay drops the request in any case).
        self._server.gui.configure_theme(show_share_button=False)
        self._on_answer = on_answer
        self._lock = threading.Lock()
        self._modal: Any = None
        self.prompt_message = ""
        """What the open prompt last said under its Submit button (a refusal)."""
        self._num_drones = num_drones
        self._server.scene.set_up_direction("+z")
        self._draw_site(site)
        self._swarm = SwarmMarkers(self._server, num_drones, site.water_level_m)
        self._path: Any = None
        self._centre_m = np.array([site.size_m / 2.0, site.size_m / 2.0, 20.0])
        self._status = self._server.gui.add_markdown("Mission starting …")
        self._overlays = SwarmOverlays(self._server)
        self._server.on_client_connect(self._on_connect)

    def _draw_site(self, site: Site) -> None:
        """The site once: lights, ground, water, bodies, flood line and the 10 m grid
        (:func:`app.viewer.site_drawing.draw_site`)."""
        draw_site(self._server.scene, site)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        """Point a new viewer's camera at the swarm, from behind and above."""
        client.camera.up_direction = (0.0, 0.0, 1.0)
        centre = self._centre_m
        client.camera.position = tuple(centre + CAMERA_OFFSET_M)
        client.camera.look_at = tuple(centre)

    # --- SessionView ---------------------------------------------------------------------

    def update(self, snapshot: SwarmSnapshot) -> None:
        """Move the drones and redraw the planned path."""
        self._swarm.update(snapshot.positions_m, snapshot.velocities_mps)
        self._centre_m = np.asarray(snapshot.positions_m, dtype=np.float64).mean(axis=0)
        path = np.asarray(snapshot.path_m, dtype=np.float32)
        if len(path) >= 2:
            segments = np.stack([path[:-1], path[1:]], axis=1)
            if self._path is None:
                self._path = self._server.scene.add_line_segments(
                    "/swarm/path", points=segments, colors=PATH_RGB, thickness=0.35
                )
            else:
                self._path.points = segments
        self._overlays.update(snapshot, time.monotonic())
        self._status.content = (
            f"**Scene** {snapshot.scene.replace('_', ' ')} · "
            f"**formation** {_FORMATION_LABELS.get(snapshot.formation, snapshot.formation)}"
            f" · **t** {snapshot.sim_time_s:.0f} s · grid squares {GRID_CELL_M:g} m"
        )

    def show_prompt(self, query: PendingQuery) -> None:
        """Open the prompt as a modal form, pre-filled with the current behaviour."""
        current = query.query.current.to_dict()
        with self._lock:
            self._close_modal_locked()
            gui = self._server.gui
            modal = gui.add_modal("How should the swarm behave here?")
            with modal:
                scale = vocabulary().ratings
                gui.add_markdown(
                    "Rate what you see, then set the behaviour you would prefer. "
                    f"Ratings: {scale.anchors}."
                )

                def slider(s: PromptSlider, value: float) -> Any:
                    return gui.add_slider(
                        s.label, min=s.low, max=s.high, step=s.step, initial_value=value
                    )

                rating_sliders, behaviour_sliders = prompt_sliders()
                ratings = {r.key: slider(r, scale.default) for r in rating_sliders}
                controls = {
                    b.key: slider(b, _on_step(current[b.key], b.low, b.high, b.step))
                    for b in behaviour_sliders
                }
                submit = gui.add_button("Submit")
                message = gui.add_markdown("")

            @submit.on_click
            def _(_: Any) -> None:
                answer = validated_answer(
                    {k: s.value for k, s in ratings.items()},
                    {n: c.value for n, c in controls.items()},
                )
                error = (
                    answer if isinstance(answer, str) else self._on_answer(query.query_id, *answer)
                )
                if error is not None:
                    self.prompt_message = error
                    message.content = f"**{error}**"

            self.prompt_message = ""
            self._modal = modal

    def _close_modal_locked(self) -> None:
        if self._modal is not None:
            self._modal.close()
            self._modal = None

    def show_ratings(self, ratings: dict[str, int]) -> None:
        """Colour the swarm's trail by the ratings just given."""
        self._overlays.show_ratings(ratings)

    def clear_prompt(self) -> None:
        with self._lock:
            self._close_modal_locked()

    def notify(self, title: str, body: str) -> None:
        for client in self._server.get_clients().values():
            client.add_notification(title, body, auto_close_seconds=5.0)

    def close(self) -> None:
        self._server.stop()
