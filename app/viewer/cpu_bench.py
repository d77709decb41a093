"""The 3D view's CPU per frame: ``python -m app.viewer.bench --cpu --json``.

Builds a session's view as the console does (:func:`app.services.launch.session_viewer`:
the site from :mod:`sim.site_cache` and a :class:`app.viewer.scene.SessionViewer`),
connects one websocket client to its viser server (subprotocol ``viser-v<version>``,
the camera message a browser sends on connect, every frame read and decoded, and the
camera viser sets echoed back once per frame that moves it, as a page's camera controls
report their camera), and flies a real five-drone :class:`sim.mission.Mission`
(fixed preference, no guidance). Each wall period of 50 ms the mission steps one
control period (50 ms of simulated time, so frame *k* is the same swarm in every run)
and :meth:`SessionViewer.draw` is called on viser's event loop, the way
:meth:`SessionViewer.update` schedules it. After ``--warmup`` seconds of frames the
window of ``--seconds`` is measured.

Printed (JSON with ``--json``):

- ``view_cpu_ms_per_frame``: CPU time of viser's event-loop thread over the window
  (the draws, message serialisation and sending, the client's camera reports) per frame
  drawn; ``draw_cpu_ms_per_frame`` the part inside ``draw`` itself;
- ``view_kib_per_frame`` / ``messages_per_frame`` / ``websocket_frames_per_frame``:
  websocket payload, viser messages and websocket frames the client received per frame
  drawn;
- ``mission_cpu_ms_per_frame``: the reference measured in the same run, the CPU time of
  ``Mission.step`` and ``Mission.snapshot`` per frame (one control period), and
  ``view_over_mission`` the ratio (machines differ, the ratio less);
- ``frames``, ``seconds``, ``late_frames`` (frames drawn more than a period late).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib.metadata import version
from typing import Any, cast

import msgspec
import numpy as np
import zstandard
from viser import _messages as viser_messages
from websockets.asyncio.client import connect

from app.loadtest import camera_message
from app.services.launch import session_viewer
from sim.behaviour import DEFAULT
from sim.mission import Mission
from sim.protocols import FixedPreference, NoGuidance
from sim.records import MissionConfig, SwarmSnapshot

FRAME_PERIOD_S = 1.0 / 20.0
"""The view's pose updates: 20 Hz, as the session runner pushes them."""
CAMERA_SETTERS = {
    "SetCameraPositionMessage": "position",
    "SetCameraLookAtMessage": "look_at",
    "SetCameraUpDirectionMessage": "up_direction",
}
"""The messages that move a client's camera, and what each sets."""


def frame_messages(frame: bytes, decompressor: zstandard.ZstdDecompressor) -> list[dict[str, Any]]:
    """The viser messages in one websocket frame (16-byte header of sizes, the
    zstd-compressed msgpack of ``{"messages": [...], ...}``, raw buffers after it)."""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = decompressor.decompress(frame[16 : 16 + compressed], max_output_size=size)
    messages: list[dict[str, Any]] = msgspec.msgpack.decode(inner)["messages"]
    return messages


def camera_report(camera: Mapping[str, tuple[float, ...]]) -> bytes:
    """A browser's camera report of ``camera`` (position, look-at, up direction)."""
    message = viser_messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=cast(tuple[float, float, float], tuple(camera["position"])),
        fov=1.3,
        near=0.01,
        far=1000.0,
        image_height=720,
        image_width=1280,
        look_at=cast(tuple[float, float, float], tuple(camera["look_at"])),
        up_direction=cast(tuple[float, float, float], tuple(camera["up_direction"])),
    )
    return msgspec.msgpack.encode(message.as_serializable_dict())


@dataclass
class Received:
    """What the client has received: frames as ``(wall time, bytes, messages)``."""

    frames: list[tuple[float, int, int]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def between(self, start: float, end: float) -> tuple[int, int, int]:
        """Websocket frames, bytes and messages received in ``[start, end)``."""
        with self.lock:
            inside = [(n, m) for t, n, m in self.frames if start <= t < end]
        return len(inside), sum(n for n, _ in inside), sum(m for _, m in inside)


async def _client(url: str, received: Received, stop: asyncio.Event) -> None:
    decompressor = zstandard.ZstdDecompressor()
    camera: dict[str, tuple[float, ...]] = {
        "position": (0.0, 0.0, 50.0),
        "look_at": (0.0, 0.0, 0.0),
        "up_direction": (0.0, 0.0, 1.0),
    }
    protocol = f"viser-v{version('viser')}"
    async with connect(url, subprotocols=[protocol], max_size=None) as ws:  # type: ignore[list-item]
        await ws.send(camera_message())
        while not stop.is_set():
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.2)
            except TimeoutError:
                continue
            data = frame if isinstance(frame, bytes) else frame.encode()
            messages = frame_messages(data, decompressor)
            with received.lock:
                received.frames.append((time.monotonic(), len(data), len(messages)))
            moved = False
            for message in messages:
                what = CAMERA_SETTERS.get(str(message.get("type")))
                if what is not None:
                    camera[what] = tuple(float(v) for v in message[what])
                    moved = True
            if moved:
                await ws.send(camera_report(camera))


@contextlib.contextmanager
def connected_client(port: int) -> Iterator[Received]:
    """One websocket client of the viser server on ``port``, in a thread of its own."""
    received = Received()
    loop = asyncio.new_event_loop()
    stop = asyncio.Event()
    done: concurrent.futures.Future[None] = concurrent.futures.Future()

    def run() -> None:
        try:
            loop.run_until_complete(_client(f"ws://127.0.0.1:{port}", received, stop))
            done.set_result(None)
        except BaseException as exc:  # reported by the caller
            done.set_exception(exc)

    thread = threading.Thread(target=run, name="cpu-bench-client", daemon=True)
    thread.start()
    try:
        yield received
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join(timeout=10.0)
        loop.close()
        done.result(timeout=0)


def _thread_cpu_clock(loop: asyncio.AbstractEventLoop) -> int:
    """The CPU-time clock of the thread that runs ``loop``."""
    ident: concurrent.futures.Future[int] = concurrent.futures.Future()
    loop.call_soon_threadsafe(lambda: ident.set_result(threading.get_ident()))
    return time.pthread_getcpuclockid(ident.result(timeout=10.0))


def measure(*, seconds: float, warmup_s: float, seed: int = 0) -> dict[str, Any]:
    """The view's CPU per frame (see the module's docstring)."""
    frames_total = round((warmup_s + seconds) / FRAME_PERIOD_S)
    warmup_frames = round(warmup_s / FRAME_PERIOD_S)
    config = MissionConfig(seed=seed, num_drones=5, max_duration_s=warmup_s + seconds + 60.0)
    view = session_viewer(config, title="cpu bench", host="127.0.0.1")
    from app.viewer.scene import SessionViewer

    assert isinstance(view, SessionViewer)
    loop = view._server.get_event_loop()
    view_clock = _thread_cpu_clock(loop)
    draw_cpu = [0.0]

    def draw(snapshot: SwarmSnapshot) -> None:
        t0 = time.thread_time()
        view.draw(snapshot)
        draw_cpu[0] += time.thread_time() - t0

    try:
        with (
            Mission(config, FixedPreference(DEFAULT), NoGuidance()) as mission,
            connected_client(view.port) as received,
        ):
            deadline = time.monotonic() + 30.0
            while not view._server.get_clients():
                if time.monotonic() > deadline:
                    raise RuntimeError("the bench's client never connected to the view")
                time.sleep(0.05)
            mission_cpu = 0.0
            late = 0
            start = view_start = 0.0
            draw_start = 0.0
            next_frame = time.monotonic()
            for k in range(frames_total):
                if k == warmup_frames:
                    start = time.monotonic()
                    view_start = time.clock_gettime(view_clock)
                    draw_start, mission_cpu, late = draw_cpu[0], 0.0, 0
                t0 = time.thread_time()
                mission.step()
                snapshot = mission.snapshot()
                mission_cpu += time.thread_time() - t0
                loop.call_soon_threadsafe(draw, snapshot)
                next_frame += FRAME_PERIOD_S
                delay = next_frame - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -FRAME_PERIOD_S:
                    late += 1
            # the last frame's messages: drawn, sent and received
            time.sleep(3 * FRAME_PERIOD_S)
            view_cpu = time.clock_gettime(view_clock) - view_start
            end = time.monotonic()
            draws = draw_cpu[0] - draw_start
            nframes, nbytes, nmessages = received.between(start, end)
    finally:
        view.close()
    frames = frames_total - warmup_frames
    view_ms = 1e3 * view_cpu / frames
    mission_ms = 1e3 * mission_cpu / frames
    return {
        "frames": frames,
        "seconds": round(end - start, 2),
        "late_frames": late,
        "view_cpu_ms_per_frame": round(view_ms, 3),
        "draw_cpu_ms_per_frame": round(1e3 * draws / frames, 3),
        "view_kib_per_frame": round(nbytes / 1024.0 / frames, 3),
        "messages_per_frame": round(nmessages / frames, 2),
        "websocket_frames_per_frame": round(nframes / frames, 2),
        "mission_cpu_ms_per_frame": round(mission_ms, 3),
        "view_over_mission": round(view_ms / mission_ms, 3) if mission_ms > 0 else None,
        "sim_time_s": round(float(mission.sim_time_s), 2),
        "swarm_speed_mps": round(float(np.linalg.norm(snapshot.velocities_mps, axis=1).mean()), 2),
    }
