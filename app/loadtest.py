"""``python -m app.loadtest``: how many participants the console holds in real time.

Each simulated participant goes through the flow a participant's browser goes through
(``frontend/static/join.js``, ``session.js``): the study's intro and the vocabulary,
the consent (``POST /api/join/{study}/consent``, which creates the session), the
practice question's event, the session page, the explicit start
(``POST /api/sessions/{id}/start``), the 3D view's page and its websocket through the
console's relay (``/s/<token>/view``, subprotocol ``viser-v<version>``), holding it and
reading every frame as the viser client does. On connect it sends the camera message a
browser sends (viser counts a client as connected only from its first camera message:
the console then points its camera at the swarm). It polls its session's status once a
second after the previous poll has finished (``POLL_MS`` and ``repeat`` in the page's
JavaScript), and answers every question over REST as soon as it appears, seen either
in the view (the prompt's modal arrives in a frame) or in a status poll: ratings and a
behaviour drawn within the ranges of ``GET /api/vocabulary``. At the end it finishes
its session (``POST /api/sessions/{id}/finish``). On a console without 3D views
(``PLBA_VIEWER=false``: the start's ``view`` is false) it loads neither the view's page
nor its websocket, as the page does; ``sessions_with_view`` counts the sessions that had
one.

The run prints one JSON line::

    {"sessions": 6, "sim_rate_min": 0.97, "sim_rate_median": 0.99, "answer_ms_p50": …,
     "answer_ms_p99": …, "status_ms_p99": …, "view_kib_s_per_session": …,
     "worker_rss_mib_per_session": …, "errors": 0, "error_samples": [], "machine": {…}, …}

``sim_rate_*`` are simulated seconds per wall second of each session over the measured
window (after ``--warmup-s`` from the moment every session has started), from the
``sim_time_s`` the status API reports (the swarm hovers while a question is open, so
the time a question waits for its answer counts against it). Latencies are over the
measured window. ``worker_rss_mib_per_session`` is the growth of the resident memory of
the console's process and its children from before the first session to the end of the
window, over the sessions (null against ``--base-url`` unless ``--pid`` names the
console's processes). ``errors`` counts failed requests and dropped websockets.

Without ``--base-url`` the run starts ``python -m app`` itself (``--executor ray``: the
console and a local Ray, each session in a Ray actor, a process of its own;
``--executor inprocess``: each session in a thread of the console; loopback, a free port, a
temporary SQLite file, a generated admin token, ``PLBA_MAX_RUNNING_SESSIONS`` set to the
sessions and the consent, page-event and label-resume limits raised, since every
participant comes from 127.0.0.1: the join page's first call, a resume with the Prolific
label and no cookie, counts against ``PLBA_LABEL_RESUME_PER_HOUR``) and stops it
afterwards. Against your own console, note that every simulated participant consents
from the load generator's address: raise ``PLBA_CONSENT_PER_HOUR``,
``PLBA_EVENTS_PER_MINUTE``, ``PLBA_LABEL_RESUME_PER_HOUR`` and
``PLBA_MAX_RUNNING_SESSIONS`` there.

``--find-capacity`` searches the most sessions with ``sim_rate_min >= 0.95``,
``answer_ms_p99 <= 250`` and no errors (doubling, then bisection; a fresh console for
each step when it starts its own), after measuring the machine's ``rtf_5``
(:func:`sim.bench.bench_rtf`, one 120 s five-drone mission in a process of its own).
``--cpus N`` runs the started console, its local Ray and the session workers on the
machine's first N cores (CPU affinity), for the capacity on one core against two.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import os
import random
import secrets
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import msgspec
import websockets
import zstandard
from viser import _messages as viser_messages
from websockets.asyncio.client import ClientConnection, connect

logger = logging.getLogger("app.loadtest")

POLL_S = 1.0
"""The session page's status poll: ``POLL_MS`` in ``frontend/static/session.js``, the
next poll ``POLL_MS`` after the previous one has finished (``repeat`` in ``api.js``)."""
MIN_SIM_RATE = 0.95
"""Capacity: every session's simulated seconds per wall second at least this."""
MAX_ANSWER_MS_P99 = 250.0
"""Capacity: the 99th percentile of answer latency at most this."""
ERROR_SAMPLES = 8
"""Distinct error messages kept in ``error_samples``."""
REQUEST_TIMEOUT_S = 60.0
START_TIMEOUT_S = 600.0
"""How long the sessions may take to start, all together, before the run gives up on
the slow ones (each counts as an error)."""
MODAL_MARK = b"GuiModalMessage"
"""The viser message that opens the prompt (``SessionScene.show_prompt``), as its name
stands in a frame's msgpack."""


# --- statistics --------------------------------------------------------------------------


def percentile(values: Sequence[float], q: float) -> float | None:
    """The ``q``-th percentile (0–100) of ``values``, linear between closest ranks (as
    numpy's default); None for no values.

    Raises:
        ValueError: ``q`` is outside 0–100.
    """
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"q must lie in 0–100, not {q}")
    ordered = sorted(values)
    if not ordered:
        return None
    rank = (len(ordered) - 1) * q / 100.0
    low = math.floor(rank)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (rank - low)


@dataclass(frozen=True)
class StatusSample:
    """One status poll: when the console answered (wall clock, the request's midpoint),
    the session's simulated time and state, and how long the request took."""

    wall_s: float
    sim_time_s: float
    state: str
    latency_ms: float


def sim_rate(samples: Sequence[StatusSample], start_s: float, end_s: float) -> float | None:
    """Simulated over wall seconds between the first and the last poll inside
    ``[start_s, end_s]`` while the session was running; None with fewer than two such
    polls or no wall time between them."""
    inside = [s for s in samples if start_s <= s.wall_s <= end_s and s.state == "running"]
    if len(inside) < 2 or inside[-1].wall_s <= inside[0].wall_s:
        return None
    first, last = inside[0], inside[-1]
    return (last.sim_time_s - first.sim_time_s) / (last.wall_s - first.wall_s)


def search_capacity(passes: Callable[[int], bool], *, start: int, limit: int) -> int:
    """The largest N in 1…``limit`` for which ``passes(N)``, assuming that passing is
    monotone in N: double from ``start`` until a step fails or ``limit`` is reached,
    then bisect between the last pass and the first failure. 0 when even 1 fails.

    Raises:
        ValueError: ``start`` is below 1 or above ``limit``.
    """
    if not 1 <= start <= limit:
        raise ValueError(f"start must lie in 1…limit ({limit}), not {start}")
    low, n = 0, start
    while True:
        if not passes(n):
            high = n
            break
        low = n
        if n == limit:
            return n
        n = min(2 * n, limit)
    while high - low > 1:
        middle = (low + high) // 2
        if passes(middle):
            low = middle
        else:
            high = middle
    return low


def meets_capacity(result: dict[str, Any]) -> bool:
    """Whether one run holds its sessions: ``sim_rate_min >= 0.95``,
    ``answer_ms_p99 <= 250`` (a run that answered no question shows nothing) and no
    errors."""
    rate, answer = result.get("sim_rate_min"), result.get("answer_ms_p99")
    return (
        result.get("errors") == 0
        and rate is not None
        and rate >= MIN_SIM_RATE
        and answer is not None
        and answer <= MAX_ANSWER_MS_P99
    )


# --- processes ---------------------------------------------------------------------------


def _children(pid: int) -> list[int]:
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):
            found.extend(int(c) for c in task.read_text().split())
    return found


def rss_mib(pids: Sequence[int]) -> float | None:
    """Resident memory of ``pids`` and all their descendants (each counted once), in
    MiB, from ``/proc``; None when none of them can be read."""
    seen: set[int] = set()
    todo = list(pids)
    total_kib, read = 0, False
    while todo:
        pid = todo.pop()
        if pid in seen:
            continue
        seen.add(pid)
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            continue
        for line in status.splitlines():
            if line.startswith("VmRSS:"):
                total_kib += int(line.split()[1])
                read = True
        todo.extend(_children(pid))
    return total_kib / 1024.0 if read else None


def machine() -> dict[str, Any]:
    """The machine the run measures: its cores and its load average at the start."""
    one, five, fifteen = os.getloadavg()
    return {
        "cores": os.cpu_count(),
        "load_avg_1m": round(one, 2),
        "load_avg_5m": round(five, 2),
        "load_avg_15m": round(fifteen, 2),
    }


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _source_root() -> Path:
    """The directory holding the ``app`` package this process runs (the started console
    imports the same code)."""
    return Path(__file__).resolve().parents[1]


@dataclass
class StartedConsole:
    """``python -m app`` on 127.0.0.1, a free port and a temporary database, for one run."""

    base_url: str
    admin_token: str
    process: subprocess.Popen[bytes]
    log_path: Path

    def log_tail(self, lines: int = 30) -> str:
        text = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])


@contextlib.contextmanager
def started_console(
    max_running: int,
    *,
    executor: str | None = None,
    cpus: int | None = None,
    timeout_s: float = 300.0,
) -> Iterator[StartedConsole]:
    """Start a console of its own for a run and stop it (Ctrl-C, then kill) afterwards.

    Every ``PLBA_*`` variable of the environment passes through (``PLBA_EXECUTOR`` …)
    except those set here: host, port, database, admin token, no demo study, the running
    cap at ``max_running``, the consent, page-event and label-resume limits raised, and
    ``PLBA_EXECUTOR`` when ``executor`` is given (``ray``: the console starts its local Ray
    and every session runs in a Ray actor, a process of its own; ``inprocess``: threads).
    With ``cpus``, the console and every process it starts (its local Ray, the session
    workers) run on the machine's first ``cpus`` cores only (CPU affinity; its local Ray
    counts the cores it may use).

    Raises:
        RuntimeError: the console exited or was not healthy within ``timeout_s``.
    """
    with tempfile.TemporaryDirectory(prefix="plba-loadtest-") as tmp:
        port = _free_port()
        token = secrets.token_urlsafe(32)
        env = dict(os.environ)
        source = str(_source_root())
        env["PYTHONPATH"] = os.pathsep.join(p for p in (source, env.get("PYTHONPATH")) if p)
        env.update(
            PLBA_HOST="127.0.0.1",
            PLBA_PORT=str(port),
            PLBA_DB_PATH=str(Path(tmp) / "plba.sqlite"),
            PLBA_ADMIN_TOKEN=token,
            PLBA_PUBLIC_URL=f"http://127.0.0.1:{port}",
            PLBA_SEED_DEMO="false",
            PLBA_MAX_RUNNING_SESSIONS=str(max_running),
            PLBA_CONSENT_PER_HOUR="1000000",
            PLBA_EVENTS_PER_MINUTE="1000000",
            PLBA_LABEL_RESUME_PER_HOUR="1000000",
        )
        if executor is not None:
            env["PLBA_EXECUTOR"] = executor
        pin: Callable[[], None] | None = None
        if cpus is not None:
            cores = sorted(os.sched_getaffinity(0))
            if not 1 <= cpus <= len(cores):
                raise ValueError(f"cpus must lie in 1…{len(cores)} (this machine's), not {cpus}")
            chosen = set(cores[:cpus])

            def pin() -> None:
                os.sched_setaffinity(0, chosen)

        log_path = Path(tmp) / "console.log"
        with log_path.open("wb") as log:
            process = subprocess.Popen(
                [sys.executable, "-m", "app", "--log-level", "warning"],
                cwd=tmp,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                preexec_fn=pin,
            )
        console = StartedConsole(f"http://127.0.0.1:{port}", token, process, log_path)
        try:
            _wait_healthy(console, timeout_s)
            yield console
        finally:
            _stop(process)


def _wait_healthy(console: StartedConsole, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if console.process.poll() is not None:
            raise RuntimeError(
                f"the console exited with {console.process.returncode}:\n{console.log_tail()}"
            )
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{console.base_url}/api/health", timeout=2.0).status_code == 200:
                return
        time.sleep(0.2)
    raise RuntimeError(f"the console was not healthy in {timeout_s:.0f} s:\n{console.log_tail()}")


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGINT)
    try:
        process.wait(60)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(60)


def measure_rtf_5(duration_s: float = 120.0) -> float:
    """``rtf_5`` of :mod:`sim.bench` alone: one five-drone mission, the first in a
    process of its own (as ``python -m sim.bench`` measures it)."""
    code = f"from sim.bench import bench_rtf; print(bench_rtf(5, {float(duration_s)!r})[0])"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(_source_root()), env.get("PYTHONPATH")) if p
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"sim.bench's rtf_5 failed: {done.stderr[-2000:]}")
    return float(done.stdout.strip().splitlines()[-1])


# --- one participant ---------------------------------------------------------------------


class Errors:
    """Failed requests and dropped websockets of a run: a count and a few samples."""

    def __init__(self) -> None:
        self.count = 0
        self.samples: list[str] = []

    def add(self, message: str) -> None:
        self.count += 1
        logger.warning("%s", message)
        if len(self.samples) < ERROR_SAMPLES and message not in self.samples:
            self.samples.append(message[:300])


@dataclass
class Window:
    """The measured stretch of a run (wall clock, ``time.monotonic``): set once every
    session has started, the warm-up ahead of it."""

    start_s: float = math.inf
    end_s: float = math.inf
    opened: asyncio.Event = field(default_factory=asyncio.Event)


@dataclass
class Vocabulary:
    """What an answer may say (``GET /api/vocabulary``): each rating's name and the
    scale, each behaviour's range and slider step."""

    ratings: list[str]
    rating_low: int
    rating_high: int
    behaviours: list[tuple[str, float, float, float]]

    @classmethod
    def from_json(cls, body: dict[str, Any]) -> Vocabulary:
        scale = body["ratings"]
        return cls(
            ratings=[str(item["name"]) for item in scale["items"]],
            rating_low=int(scale["low"]),
            rating_high=int(scale["high"]),
            behaviours=[
                (str(b["name"]), float(b["low"]), float(b["high"]), float(b["step"]))
                for b in body["behaviours"]
            ],
        )

    def answer(self, rng: random.Random) -> dict[str, Any]:
        """A plausible answer: ratings on the scale, a behaviour on each slider's steps."""
        preferred: dict[str, float] = {}
        for name, low, high, step in self.behaviours:
            value = rng.uniform(low, high)
            if step > 0:
                value = low + round((value - low) / step) * step
            preferred[name] = round(min(max(value, low), high), 6)
        return {
            "ratings": {r: rng.randint(self.rating_low, self.rating_high) for r in self.ratings},
            "preferred": preferred,
        }


def camera_message() -> bytes:
    """The camera a browser's viser client reports on connect (a 1280 × 720 view)."""
    message = viser_messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=(0.0, 0.0, 50.0),
        fov=1.3,
        near=0.01,
        far=1000.0,
        image_height=720,
        image_width=1280,
        look_at=(0.0, 0.0, 0.0),
        up_direction=(0.0, 0.0, 1.0),
    )
    return msgspec.msgpack.encode(message.as_serializable_dict())


def frame_opens_prompt(frame: bytes, decompressor: zstandard.ZstdDecompressor) -> bool:
    """Whether a viser frame (16-byte header of sizes, zstd-compressed msgpack, raw
    buffers) carries the prompt's modal; False for anything undecodable."""
    if len(frame) < 16:
        return False
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    try:
        inner = decompressor.decompress(frame[16 : 16 + compressed], max_output_size=size)
    except zstandard.ZstdError:
        return False
    return MODAL_MARK in inner


@dataclass
class ParticipantResult:
    index: int
    session_id: str | None = None
    started: bool = False
    samples: list[StatusSample] = field(default_factory=list)
    answers: list[tuple[float, float]] = field(default_factory=list)
    """(wall time of the answer, its latency in ms)"""
    view_bytes: list[tuple[float, int]] = field(default_factory=list)
    """(wall time, bytes) of every frame of the view"""
    prompts_seen: int = 0
    """frames of the view that opened a prompt"""
    view: bool = True
    """whether the console drew the session's 3D view (its start's ``view``): without
    one (``PLBA_VIEWER=false``) the participant holds no view websocket"""


class Participant:
    """One simulated participant's browser (see the module's docstring)."""

    def __init__(
        self,
        index: int,
        base_url: str,
        study_id: str,
        run_tag: str,
        window: Window,
        errors: Errors,
        seed: int,
    ) -> None:
        self.result = ParticipantResult(index)
        self._base_url = base_url.rstrip("/")
        self._study_id = study_id
        self._label = f"load-{run_tag}-{index}"
        self._window = window
        self._errors = errors
        self._rng = random.Random(seed * 100_003 + index)
        self._answered: set[str] = set()
        self._answering: set[str] = set()
        self._modal = asyncio.Event()
        self._auth: dict[str, str] = {}
        self._vocabulary: Vocabulary | None = None
        self.ready = asyncio.Event()

    def _fail(self, what: str, detail: object) -> None:
        self._errors.add(f"participant {self.result.index}: {what}: {detail}")

    async def _request(
        self, client: httpx.AsyncClient, method: str, path: str, what: str, **kwargs: Any
    ) -> tuple[httpx.Response | None, float]:
        """A request and its latency in ms; None (an error recorded) when it did not
        complete."""
        t0 = time.monotonic()
        try:
            response = await client.request(method, path, **kwargs)
        except httpx.HTTPError as exc:
            self._fail(what, f"{type(exc).__name__}: {exc}")
            return None, 1e3 * (time.monotonic() - t0)
        return response, 1e3 * (time.monotonic() - t0)

    async def _expect(
        self,
        client: httpx.AsyncClient,
        method: str,
        path: str,
        what: str,
        codes: set[int],
        **kwargs: Any,
    ) -> httpx.Response | None:
        response, _ = await self._request(client, method, path, what, **kwargs)
        if response is None:
            return None
        if response.status_code not in codes:
            self._fail(what, f"{response.status_code} {response.text[:200]}")
            return None
        return response

    async def run(self) -> ParticipantResult:
        try:
            async with httpx.AsyncClient(base_url=self._base_url, timeout=REQUEST_TIMEOUT_S) as c:
                token = await self._join(c)
                if token is None:
                    return self.result
                self.ready.set()
                await self._window.opened.wait()
                view = asyncio.create_task(self._view(token)) if self.result.view else None
                try:
                    await self._poll(c)
                finally:
                    if view is not None:
                        view.cancel()
                        with contextlib.suppress(asyncio.CancelledError):
                            await view
                await self._expect(
                    c,
                    "POST",
                    f"/api/sessions/{self.result.session_id}/finish",
                    "finish",
                    {200},
                    headers=self._auth,
                )
        finally:
            self.ready.set()
        return self.result

    async def _join(self, client: httpx.AsyncClient) -> str | None:
        """From the study link to a started session: its token, or None (errors noted)."""
        base = f"/api/join/{self._study_id}"
        who = {"PROLIFIC_PID": self._label}
        if await self._expect(client, "GET", base, "study intro", {200}) is None:
            return None
        words = await self._expect(client, "GET", "/api/vocabulary", "vocabulary", {200})
        if words is None:
            return None
        self._vocabulary = Vocabulary.from_json(words.json())
        if await self._expect(client, "POST", f"{base}/resume", "resume", {404}, json=who) is None:
            return None
        joined = await self._expect(
            client, "POST", f"{base}/consent", "consent", {200}, json={**who, "agree": True}
        )
        if joined is None:
            return None
        body = joined.json()
        token, session_id = str(body["token"]), str(body["session_id"])
        self.result.session_id = session_id
        self._auth = {"Authorization": f"Bearer {token}"}
        steps: list[tuple[str, str, str, set[int], dict[str, Any]]] = [
            (
                "POST",
                f"/api/sessions/{session_id}/events",
                "practice event",
                {204},
                {"json": {"kind": "practice_done", "elapsed_s": 20.0}, "headers": self._auth},
            ),
            ("GET", f"/s/{token}", "session page", {200}, {}),
            ("GET", f"/s/{token}/id", "session id", {200}, {}),
        ]
        for method, path, what, codes, kwargs in steps:
            if await self._expect(client, method, path, what, codes, **kwargs) is None:
                return None
        started = await self._expect(
            client,
            "POST",
            f"/api/sessions/{session_id}/start",
            "start",
            {200},
            headers=self._auth,
        )
        if started is None:
            return None
        self.result.started = True
        # As the page does: no view where the console draws none (PLBA_VIEWER=false).
        self.result.view = started.json().get("view", True) is not False
        if self.result.view and (
            await self._expect(client, "GET", f"/s/{token}/view/", "view page", {200}) is None
        ):
            return None
        return token

    async def _poll(self, client: httpx.AsyncClient) -> None:
        """The page's status poll until the window ends; each poll and each prompt seen
        in the view may start an answer."""
        path = f"/api/sessions/{self.result.session_id}"
        answers: set[asyncio.Task[None]] = set()
        modal_wait = asyncio.create_task(self._modal.wait())
        try:
            while time.monotonic() < self._window.end_s:
                t0 = time.monotonic()
                response, latency = await self._request(
                    client, "GET", path, "status", headers=self._auth
                )
                if response is not None and response.status_code != 200:
                    self._fail("status", f"{response.status_code} {response.text[:200]}")
                elif response is not None:
                    state = response.json()
                    self.result.samples.append(
                        StatusSample(
                            (t0 + time.monotonic()) / 2.0,
                            float(state["sim_time_s"]),
                            str(state["state"]),
                            latency,
                        )
                    )
                    if state.get("awaiting_view"):
                        # as the page does once its 3D view shows the scene
                        await self._expect(
                            client,
                            "POST",
                            f"{path}/events",
                            "view shown",
                            {204},
                            json={"kind": "view_shown"},
                            headers=self._auth,
                        )
                    if state["pending_query_id"]:
                        self._spawn(answers, client, str(state["pending_query_id"]))
                # The next poll POLL_S after this one finished; a prompt in the view
                # is answered at once meanwhile.
                next_poll = time.monotonic() + POLL_S
                while (left := min(next_poll, self._window.end_s) - time.monotonic()) > 0:
                    done, _ = await asyncio.wait({modal_wait}, timeout=left)
                    if done:
                        self._modal.clear()
                        modal_wait = asyncio.create_task(self._modal.wait())
                        self._spawn(answers, client, None)
            if answers:
                await asyncio.wait(answers, timeout=REQUEST_TIMEOUT_S)
        finally:
            modal_wait.cancel()

    def _spawn(
        self, tasks: set[asyncio.Task[None]], client: httpx.AsyncClient, query_id: str | None
    ) -> None:
        if query_id is not None and (query_id in self._answered or query_id in self._answering):
            return
        task = asyncio.create_task(self._answer(client, query_id))
        tasks.add(task)
        task.add_done_callback(tasks.discard)

    async def _answer(self, client: httpx.AsyncClient, query_id: str | None) -> None:
        session = f"/api/sessions/{self.result.session_id}"
        if query_id is None:  # seen in the view: which question is open?
            pending = await self._expect(
                client,
                "GET",
                f"{session}/queries/pending",
                "pending query",
                {200, 204},
                headers=self._auth,
            )
            if pending is None or pending.status_code == 204:
                return
            query_id = str(pending.json()["query_id"])
        if query_id in self._answered or query_id in self._answering:
            return
        self._answering.add(query_id)
        try:
            assert self._vocabulary is not None
            t0 = time.monotonic()
            response, latency = await self._request(
                client,
                "POST",
                f"{session}/queries/{query_id}/answer",
                "answer",
                json=self._vocabulary.answer(self._rng),
                headers=self._auth,
            )
            if response is None:
                return
            if response.status_code != 201:
                self._fail("answer", f"{response.status_code} {response.text[:200]}")
                return
            self._answered.add(query_id)
            self.result.answers.append(((t0 + time.monotonic()) / 2.0, latency))
        finally:
            self._answering.discard(query_id)

    async def _view(self, token: str) -> None:
        """Hold the 3D view's websocket until cancelled, reading every frame; a dropped
        connection is an error and is opened again a second later (as viser's client
        reconnects)."""
        url = self._base_url.replace("http", "ws", 1) + f"/s/{token}/view"
        protocol = f"viser-v{version('viser')}"
        decompressor = zstandard.ZstdDecompressor()
        while True:
            try:
                async with connect(
                    url,
                    subprotocols=[protocol],  # type: ignore[list-item]
                    max_size=None,
                    open_timeout=REQUEST_TIMEOUT_S,
                ) as ws:
                    await ws.send(camera_message())
                    await self._read(ws, decompressor)
                self._fail("view websocket", "closed by the console")
            except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as exc:
                self._fail("view websocket", f"{type(exc).__name__}: {exc}")
            await asyncio.sleep(1.0)

    async def _read(self, ws: ClientConnection, decompressor: zstandard.ZstdDecompressor) -> None:
        async for frame in ws:
            data = frame if isinstance(frame, bytes) else frame.encode()
            self.result.view_bytes.append((time.monotonic(), len(data)))
            if frame_opens_prompt(data, decompressor):
                self.result.prompts_seen += 1
                self._modal.set()


# --- a run -------------------------------------------------------------------------------


def study_config(mission_s: float, query_interval_s: float) -> dict[str, Any]:
    """The load's study: speed 1 and a mission longer than the run, asking whenever the
    query policy's interval allows (a low threshold, any time in a segment, a large
    budget), so every session keeps answering."""
    return {
        "speed": 1.0,
        "mission_duration_s": min(7200.0, math.ceil(mission_s)),
        "query_threshold": 0.01,
        "query_entry_window_s": 3600.0,
        "query_interval_s": query_interval_s,
        "query_budget": 1000,
    }


@dataclass(frozen=True)
class RunOptions:
    sessions: int
    duration_s: float
    warmup_s: float
    study_id: str | None = None
    query_interval_s: float = 20.0
    seed: int = 0


async def run_load(
    base_url: str, admin_token: str, options: RunOptions, pids: Sequence[int] | None
) -> dict[str, Any]:
    """One run of ``options.sessions`` participants against the console at ``base_url``;
    ``pids`` are the console's processes (their memory is measured), None when unknown."""
    at_start = machine()
    errors = Errors()
    study_id = options.study_id
    async with httpx.AsyncClient(base_url=base_url, timeout=REQUEST_TIMEOUT_S) as admin:
        headers = {"Authorization": f"Bearer {admin_token}"}
        if study_id is None:
            mission_s = START_TIMEOUT_S + options.warmup_s + options.duration_s + 120.0
            created = await admin.post(
                "/api/studies",
                json={
                    "name": f"load test {time.strftime('%Y-%m-%d %H:%M:%S')}",
                    "config": study_config(mission_s, options.query_interval_s),
                },
                headers=headers,
            )
            if created.status_code != 201:
                raise RuntimeError(
                    f"creating the study failed: {created.status_code} {created.text}"
                )
            study_id = str(created.json()["id"])
        else:
            found = await admin.get(f"/api/studies/{study_id}", headers=headers)
            if found.status_code != 200:
                raise RuntimeError(f"--study-id {study_id}: {found.status_code} {found.text}")
    rss_before = rss_mib(pids) if pids else None
    cpu0, wall0 = time.process_time(), time.monotonic()
    window = Window()
    tag = secrets.token_hex(4)
    participants = [
        Participant(i, base_url, study_id, tag, window, errors, options.seed)
        for i in range(options.sessions)
    ]
    tasks = [asyncio.create_task(p.run()) for p in participants]
    try:
        await asyncio.wait_for(
            asyncio.gather(*(p.ready.wait() for p in participants)), START_TIMEOUT_S
        )
    except TimeoutError:
        errors.add(f"not every session started within {START_TIMEOUT_S:.0f} s")
    window.start_s = time.monotonic() + options.warmup_s
    window.end_s = window.start_s + options.duration_s
    window.opened.set()
    await asyncio.sleep(max(0.0, window.end_s - time.monotonic()))
    rss_after = rss_mib(pids) if pids else None
    results: list[ParticipantResult] = []
    for participant, outcome in zip(
        participants, await asyncio.gather(*tasks, return_exceptions=True), strict=True
    ):
        if isinstance(outcome, BaseException):
            errors.add(f"participant {participant.result.index}: {outcome!r}")
            results.append(participant.result)
        else:
            results.append(outcome)
    cpu_share = (time.process_time() - cpu0) / max(1e-9, time.monotonic() - wall0)
    return summarise(
        results,
        window,
        errors,
        at_start,
        rss_before=rss_before,
        rss_after=rss_after,
        extra={"client_cpu_percent": round(100.0 * cpu_share, 1), "study_id": study_id},
    )


def _round(value: float | None, digits: int = 3) -> float | None:
    return None if value is None or not math.isfinite(value) else round(value, digits)


def summarise(
    results: Sequence[ParticipantResult],
    window: Window,
    errors: Errors,
    at_start: dict[str, Any],
    *,
    rss_before: float | None,
    rss_after: float | None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The run's JSON line from what each participant saw inside the window."""
    start, end = window.start_s, window.end_s
    span = end - start
    rates: list[float] = []
    answers: list[float] = []
    statuses: list[float] = []
    per_session: list[dict[str, Any]] = []
    view_rates: list[float] = []
    for r in results:
        rate = sim_rate(r.samples, start, end)
        if rate is not None:
            rates.append(rate)
        elif r.started:
            errors.add(f"participant {r.index}: no simulated time measured in the window")
        inside = [s for s in r.samples if start <= s.wall_s <= end]
        statuses.extend(s.latency_ms for s in inside)
        answered = [ms for t, ms in r.answers if start <= t <= end]
        answers.extend(answered)
        kib_s = sum(n for t, n in r.view_bytes if start <= t <= end) / 1024.0 / span
        if r.started:
            view_rates.append(kib_s)
        per_session.append(
            {
                "session_id": r.session_id,
                "sim_rate": _round(rate),
                "state": r.samples[-1].state if r.samples else None,
                "polls": len(inside),
                "answers": len(answered),
                "prompts_seen": r.prompts_seen,
                "view_kib_s": _round(kib_s, 1),
            }
        )
    sessions = len(results)
    rss = None
    if rss_before is not None and rss_after is not None and sessions:
        rss = (rss_after - rss_before) / sessions
    out: dict[str, Any] = {
        "sessions": sessions,
        "sim_rate_min": _round(min(rates)) if rates else None,
        "sim_rate_median": _round(statistics.median(rates)) if rates else None,
        "answer_ms_p50": _round(percentile(answers, 50), 1),
        "answer_ms_p99": _round(percentile(answers, 99), 1),
        "status_ms_p50": _round(percentile(statuses, 50), 1),
        "status_ms_p99": _round(percentile(statuses, 99), 1),
        "view_kib_s_per_session": _round(statistics.mean(view_rates), 1) if view_rates else None,
        "sessions_with_view": sum(r.started and r.view for r in results),
        "worker_rss_mib_per_session": _round(rss, 1),
        "errors": errors.count,
        "error_samples": errors.samples,
        "machine": at_start,
        "answers": len(answers),
        "status_polls": len(statuses),
        "duration_s": span,
        "per_session": per_session,
    }
    out.update(extra or {})
    return out


def run_once(args: argparse.Namespace, sessions: int) -> dict[str, Any]:
    """One run of ``sessions`` participants: against ``--base-url``, or against a console
    started for this run alone."""
    options = RunOptions(
        sessions=sessions,
        duration_s=args.duration_s,
        warmup_s=args.warmup_s,
        study_id=args.study_id,
        query_interval_s=args.query_interval_s,
        seed=args.seed,
    )
    if args.base_url is not None:
        pids = args.pid or None
        result = asyncio.run(run_load(args.base_url, args.admin_token, options, pids))
        result["console"] = "given"
        return result
    with started_console(max_running=sessions, executor=args.executor, cpus=args.cpus) as console:
        result = asyncio.run(
            run_load(console.base_url, console.admin_token, options, [console.process.pid])
        )
        if result["errors"]:
            _say(f"the console's log, last lines:\n{console.log_tail(80)}")
        if args.console_log is not None:
            args.console_log.write_bytes(console.log_path.read_bytes())
    result["console"] = "started"
    result["executor"] = args.executor or os.environ.get("PLBA_EXECUTOR") or "ray"
    if args.cpus is not None:
        result["console_cpus"] = args.cpus
    return result


# --- the command -------------------------------------------------------------------------


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {value}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a number above 0, not {text}")
    return value


def _non_negative_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a number of at least 0, not {text}")
    return value


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line; a bad argument ends the program with a message naming it."""
    parser = argparse.ArgumentParser(
        prog="python -m app.loadtest",
        description="Simulated participants against the console: sim rate, latencies, "
        "view traffic and memory per session, as one JSON line.",
    )
    parser.add_argument(
        "--base-url", help="a running console; without it the run starts one of its own"
    )
    parser.add_argument("--admin-token", help="the console's admin token (with --base-url)")
    parser.add_argument(
        "--executor",
        choices=("ray", "inprocess"),
        help="where the started console runs its sessions (PLBA_EXECUTOR): ray, each in a "
        "Ray actor; inprocess, each in a thread of the console (default: the environment's "
        "PLBA_EXECUTOR, else ray)",
    )
    parser.add_argument("--sessions", type=_positive_int, default=3, help="participants (3)")
    parser.add_argument(
        "--duration-s",
        type=_positive_float,
        default=60.0,
        help="the measured window in wall seconds (60)",
    )
    parser.add_argument(
        "--warmup-s",
        type=_non_negative_float,
        default=15.0,
        help="wall seconds from the moment every session has started to the window (15)",
    )
    parser.add_argument(
        "--study-id",
        help="use this study (default: create one at speed 1); sim_rate is measured "
        "against 1 simulated second per wall second, so give it speed 1 too",
    )
    parser.add_argument(
        "--query-interval-s",
        type=_non_negative_float,
        default=20.0,
        help="the created study's minimum simulated time between questions (20)",
    )
    parser.add_argument(
        "--pid",
        type=_positive_int,
        action="append",
        help="a process of the console at --base-url (repeatable; its children count "
        "too): measures worker_rss_mib_per_session",
    )
    parser.add_argument("--seed", type=int, default=0, help="the answers' random seed")
    parser.add_argument(
        "--console-log",
        type=Path,
        help="copy the started console's log here after each run (its last lines are "
        "shown on stderr anyway when a run has errors)",
    )
    parser.add_argument(
        "--find-capacity",
        action="store_true",
        help="search the most sessions with sim_rate_min >= 0.95, answer_ms_p99 <= 250 "
        "and no errors (from --sessions, doubling, then bisection)",
    )
    parser.add_argument(
        "--max-sessions",
        type=_positive_int,
        default=128,
        help="the most sessions --find-capacity tries (128)",
    )
    parser.add_argument(
        "--cpus",
        type=_positive_int,
        help="run the started console (and its Ray and session workers) on this many of "
        "the machine's cores only (default: all); this load test's own participants run "
        "on any core",
    )
    parser.add_argument("--json", action="store_true", help="print the JSON line only")
    args = parser.parse_args(argv)
    if args.base_url is not None:
        parts = urlsplit(args.base_url)
        if parts.scheme not in ("http", "https") or not parts.netloc:
            parser.error(f"--base-url must be an http:// or https:// URL, not {args.base_url!r}")
        if not args.admin_token:
            parser.error("--admin-token is required with --base-url")
    else:
        if args.admin_token:
            parser.error("--admin-token goes with --base-url (a started console makes its own)")
        if args.pid:
            parser.error("--pid goes with --base-url (the started console's pid is known)")
        cores = len(os.sched_getaffinity(0))
        if args.cpus is not None and args.cpus > cores:
            parser.error(f"--cpus ({args.cpus}) is above this machine's {cores} cores")
    if args.base_url is not None and args.executor is not None:
        parser.error("--executor is the started console's (it does not go with --base-url)")
    if args.base_url is not None and args.cpus is not None:
        parser.error("--cpus is the started console's (it does not go with --base-url)")
    if args.base_url is not None and args.console_log is not None:
        parser.error("--console-log is the started console's (it does not go with --base-url)")
    if args.find_capacity and args.sessions > args.max_sessions:
        parser.error(f"--sessions ({args.sessions}) is above --max-sessions ({args.max_sessions})")
    return args


def find_capacity(args: argparse.Namespace) -> dict[str, Any]:
    """The capacity search with the machine's ``rtf_5``, measured first (nothing of the
    run's own is running then)."""
    at_start = machine()
    _say("measuring rtf_5 (one 120 s mission) …")
    rtf_5 = measure_rtf_5()
    runs: list[dict[str, Any]] = []

    def passes(n: int) -> bool:
        _say(f"{n} sessions …")
        result = run_once(args, n)
        result.pop("per_session", None)
        runs.append(result)
        ok = meets_capacity(result)
        _say(json.dumps({k: result[k] for k in _BRIEF}) + f" -> {'pass' if ok else 'fail'}")
        return ok

    capacity = search_capacity(passes, start=args.sessions, limit=args.max_sessions)
    cores = args.cpus or os.cpu_count() or 1
    return {
        "capacity": capacity,
        "console_cpus": cores,
        "rtf_5": round(rtf_5, 2),
        "capacity_over_cores_rtf5": round(capacity / (cores * rtf_5), 4),
        "criteria": {
            "sim_rate_min": f">= {MIN_SIM_RATE}",
            "answer_ms_p99": f"<= {MAX_ANSWER_MS_P99:g}",
            "errors": "== 0",
        },
        "machine": at_start,
        "runs": sorted(runs, key=lambda r: int(r["sessions"])),
    }


def _say(text: str) -> None:
    """Progress and errors, on stderr (stdout carries the JSON line alone)."""
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


_BRIEF = ("sessions", "sim_rate_min", "answer_ms_p99", "status_ms_p99", "errors")


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    # A terminated run still stops the console it started (the ``finally`` blocks run).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    try:
        result = find_capacity(args) if args.find_capacity else run_once(args, args.sessions)
    except RuntimeError as exc:
        _say(f"load test failed: {exc}")
        return 2
    if not args.json:
        _say(json.dumps(result, indent=2))
    sys.stdout.write(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
