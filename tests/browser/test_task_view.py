"""What a participant sees of the task and the swarm in a real browser, wide and narrow:
the victims, the searched area, the drones and the ghost of the behaviour being chosen
are drawn in viser's scene and change the view's pixels (each shown and hidden from the
server while the swarm hovers at a question, or the ghost drawn by moving a control)."""

from __future__ import annotations

import concurrent.futures
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.browser.conftest import ASKING_STUDY, LiveConsole
from tests.conftest import wait_for

pytestmark = pytest.mark.browser

WAIT_MS = 120_000
SIZES = [("wide", 1440, 900), ("narrow", 390, 844)]


def _session(console: LiveConsole) -> dict[str, Any]:
    study = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "task view", "config": ASKING_STUDY},
        headers=console.admin_headers,
    )
    assert study.status_code == 201, study.text
    created: dict[str, Any] = httpx.post(
        f"{console.base_url}/api/sessions",
        json={"study_id": study.json()["id"]},
        headers=console.admin_headers,
    ).json()
    return created


def _on_loop(view: Any, action: Callable[[], None]) -> None:
    """Run ``action`` on the view's viser loop (viser's messages go out from there)."""
    done: concurrent.futures.Future[None] = concurrent.futures.Future()

    def run() -> None:
        try:
            action()
            done.set_result(None)
        except BaseException as exc:
            done.set_exception(exc)

    view._server.get_event_loop().call_soon_threadsafe(run)
    done.result(timeout=30)


def _canvas(page: Any, path: Path) -> np.ndarray:
    page.frame_locator("#view").locator("canvas").first.screenshot(path=str(path))
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)


def _changed(page: Any, before: np.ndarray, path: Path, least: int) -> np.ndarray:
    """Wait (software WebGL draws a few frames a second) until at least ``least`` pixels
    of the view differ from ``before``; the mask of those that differ."""

    def differing() -> tuple[np.ndarray] | None:
        after = _canvas(page, path)
        if after.shape != before.shape:
            return None
        mask = np.abs(after - before).max(axis=2) > 40
        return (mask,) if int(mask.sum()) >= least else None

    (found,) = wait_for(
        differing,
        timeout_s=40,
        what=f"{least} pixels to change",
        pause=lambda s: page.wait_for_timeout(max(s, 0.5) * 1000),
    )
    return np.asarray(found)


def _toggled(
    page: Any, view: Any, node: str, tmp: Path, least: int
) -> tuple[np.ndarray, np.ndarray]:
    """The view with ``node`` shown, and the pixels that change when it is hidden."""
    handle = view._server.scene._handle_from_node_name[node]
    shown = _canvas(page, tmp / "shown.png")
    _on_loop(view, lambda: setattr(handle, "visible", False))
    try:
        mask = _changed(page, shown, tmp / "hidden.png", least)
    finally:
        _on_loop(view, lambda: setattr(handle, "visible", True))
    page.wait_for_timeout(1500)
    return shown, mask


@pytest.mark.parametrize(("name", "width", "height"), SIZES)
def test_victims_searched_area_drones_and_ghost_are_visible(
    console: LiveConsole,
    browser: Any,
    artifacts: Path,
    tmp_path: Path,
    name: str,
    width: int,
    height: int,
) -> None:
    created = _session(console)
    sid = created["session_id"]
    page = browser.new_page(viewport={"width": width, "height": height})
    try:
        page.goto(created["participant_url"])
        page.frame_locator("#view").locator("canvas").first.wait_for(
            state="visible", timeout=WAIT_MS
        )
        page.locator("#panel").wait_for(state="visible", timeout=WAIT_MS)  # it hovers
        view = console.app.state.plba.manager.live.viewer(sid)
        nodes = view._server.scene._handle_from_node_name
        wait_for(lambda: "/task/searched" in nodes, timeout_s=WAIT_MS / 1000, what="searched area")
        assert {"/task/victims", "/task/route", "/swarm/links"} <= set(nodes)
        page.locator("#view").scroll_into_view_if_needed()
        page.wait_for_timeout(3000)  # the panel's room reaches the view, the camera settles
        page.screenshot(path=str(artifacts / f"task-{name}-question.png"))

        # the victims: red pins on the site (the view is large enough to show several)
        shown, mask = _toggled(page, view, "/task/victims", tmp_path, least=30)
        red = shown[mask]
        assert int(((red[:, 0] > 150) & (red[:, 1] < 90) & (red[:, 2] < 110)).sum()) >= 20

        # the searched area: a pale layer on the water where the drones have looked
        shown, mask = _toggled(page, view, "/task/searched", tmp_path, least=200)
        pale = shown[mask]
        assert float(pale.mean()) > 120, "lighter than the water it lies on"

        # the drones: at least a few tens of pixels each, wherever the camera is
        _, mask = _toggled(page, view, "/swarm/drones", tmp_path, least=5 * 60)
        ys, xs = np.nonzero(mask)
        assert max(np.ptp(xs), np.ptp(ys)) >= 40, "the swarm spans tens of pixels"

        # the ghost: moving a control draws the formation asked for, in bright cyan
        before = _canvas(page, tmp_path / "before-ghost.png")
        page.locator("label:has(#q-formation-line)").click()
        spacing = page.get_by_label("Spacing between drones (m)")
        spacing.focus()
        page.keyboard.press("End")
        wait_for(lambda: view.ghost is not None, timeout_s=60, what="the ghost")
        mask = _changed(page, before, tmp_path / "ghost.png", least=150)
        after = np.asarray(Image.open(tmp_path / "ghost.png").convert("RGB"), dtype=np.int16)
        cyan = after[mask]
        cyanish = (cyan[:, 2] > 170) & (cyan[:, 1] > 150) & (cyan[:, 0] < 120)
        assert int(cyanish.sum()) >= 100, "the ghost shows in its colour"
        page.screenshot(path=str(artifacts / f"task-{name}-ghost.png"))
    finally:
        page.close()
