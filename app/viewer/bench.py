"""The 3D view's benchmark: frames per second in a headless browser and the view's
websocket traffic per session.

``python -m app.viewer.bench --json`` starts a console of its own as a process
(:func:`app.loadtest.started_console`), creates one session that never asks (so the
scene is the only thing on screen), starts its mission and opens its viser page
(``/s/<token>/view/``) in Debian's Chromium, headless with software WebGL (SwiftShader,
as the browser tests run it). After ``--warmup`` seconds (the site is sent and drawn)
it counts ``requestAnimationFrame`` callbacks inside the page for ``--seconds`` and,
over the same window, the bytes and frames the page's websocket received.

Printed (JSON with ``--json``):

- ``fps``: animation frames per second in the page over the window;
- ``view_kib_per_s`` / ``view_frames_per_s``: what the view's websocket carried per
  second over the window (the drones' poses, the overlays, the status line);
- ``connect_kib``: what it carried from opening until the window began (the site);
- ``budget_kib_per_s`` and ``within_budget``: the budget per session (:data:`BUDGET_KIB_PER_S`).

Needs the ``dev`` extra (Playwright) and ``/usr/bin/chromium``.

``python -m app.viewer.bench --cpu --json`` measures instead the CPU time of one view's
frame on viser's thread, with no browser and no console (:mod:`app.viewer.cpu_bench`):
``view_cpu_ms_per_frame``, ``messages_per_frame``, ``view_kib_per_frame`` and the
mission's own CPU per frame as the reference (``view_over_mission``).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from typing import Any

import httpx

from app.loadtest import started_console

BUDGET_KIB_PER_S = 64.0
"""The view's websocket traffic allowed per session and viewer (KiB/s): at 20 Hz pose
updates, 3.2 KiB a frame, well under what a participant's home connection carries."""
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
)
"""How the browser tests launch Chromium (tests/browser/conftest.py): software WebGL."""

_COUNT_FRAMES = """
(seconds) => new Promise((resolve) => {
  let frames = 0;
  const start = performance.now();
  const tick = (now) => {
    frames += 1;
    if (now - start < seconds * 1000) requestAnimationFrame(tick);
    else resolve({frames, elapsed_s: (now - start) / 1000});
  };
  requestAnimationFrame(tick);
})
"""


def _session(base_url: str, admin_token: str) -> dict[str, Any]:
    """A started session of a study that never asks (threshold above any uncertainty)."""
    admin = {"Authorization": f"Bearer {admin_token}"}
    study = httpx.post(
        f"{base_url}/api/studies",
        json={"name": "viewer bench", "config": {"query_threshold": 5.0, "speed": 1.0}},
        headers=admin,
        timeout=30.0,
    )
    study.raise_for_status()
    created = httpx.post(
        f"{base_url}/api/sessions",
        json={"study_id": study.json()["id"]},
        headers=admin,
        timeout=30.0,
    )
    created.raise_for_status()
    session: dict[str, Any] = created.json()
    started = httpx.post(
        f"{base_url}/api/sessions/{session['session_id']}/start",
        headers={"Authorization": f"Bearer {session['token']}"},
        timeout=60.0,
    )
    started.raise_for_status()
    return session


def measure(
    base_url: str,
    admin_token: str,
    *,
    seconds: float,
    warmup_s: float,
    viewport: tuple[int, int] = (1280, 800),
) -> dict[str, Any]:
    """Frames per second and websocket traffic of one session's view in Chromium."""
    from playwright.sync_api import WebSocket, sync_playwright

    session = _session(base_url, admin_token)
    received: list[tuple[float, int]] = []

    def on_socket(socket: WebSocket) -> None:
        def on_frame(payload: str | bytes) -> None:
            received.append((time.monotonic(), len(payload)))

        socket.on("framereceived", on_frame)

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS))
        try:
            page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
            page.on("websocket", on_socket)
            opened = time.monotonic()
            page.goto(f"{base_url}/s/{session['token']}/view/")
            page.locator("canvas").first.wait_for(state="visible", timeout=120_000)
            page.wait_for_timeout(warmup_s * 1000)
            start = time.monotonic()
            counted = page.evaluate(_COUNT_FRAMES, seconds)
            end = time.monotonic()
        finally:
            browser.close()
    window = [n for t, n in received if start <= t < end]
    before = [n for t, n in received if opened <= t < start]
    span = end - start
    kib_per_s = sum(window) / 1024.0 / span
    return {
        "viewport": f"{viewport[0]}x{viewport[1]}",
        "seconds": round(span, 2),
        "fps": round(counted["frames"] / counted["elapsed_s"], 2),
        "view_kib_per_s": round(kib_per_s, 2),
        "view_frames_per_s": round(len(window) / span, 2),
        "connect_kib": round(sum(before) / 1024.0, 1),
        "budget_kib_per_s": BUDGET_KIB_PER_S,
        "within_budget": kib_per_s <= BUDGET_KIB_PER_S,
    }


def _viewport(text: str) -> tuple[int, int]:
    try:
        width, height = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--viewport must be WIDTHxHEIGHT, got {text!r}") from None
    if width <= 0 or height <= 0:
        raise argparse.ArgumentTypeError(f"--viewport must be positive, got {text!r}")
    return width, height


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.viewer.bench", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--cpu", action="store_true", help="the view's CPU per frame, no browser (cpu_bench)"
    )
    parser.add_argument("--seconds", type=_positive, help="counting window (s; 10, with --cpu 20)")
    parser.add_argument(
        "--warmup", type=_positive, help="wait before counting (s; 8, with --cpu 3)"
    )
    parser.add_argument("--viewport", type=_viewport, default=(1280, 800), help="WIDTHxHEIGHT")
    args = parser.parse_args(argv)
    if args.cpu:
        from app.viewer.cpu_bench import measure as measure_cpu

        result = measure_cpu(seconds=args.seconds or 20.0, warmup_s=args.warmup or 3.0)
    else:
        with started_console(max_running=2) as console:
            result = measure(
                console.base_url,
                console.admin_token,
                seconds=args.seconds or 10.0,
                warmup_s=args.warmup or 8.0,
                viewport=args.viewport,
            )
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        for key, value in result.items():
            print(f"{key:>20}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
