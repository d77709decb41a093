"""The load benchmark ``python -m app.loadtest``: its arguments, its statistics, what it
reads from viser, and one short run against a console it starts itself."""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import time
from collections.abc import Callable

import pytest
import viser
import zstandard
from websockets.sync.client import connect

from app.loadtest import (
    StatusSample,
    Vocabulary,
    _children,
    camera_message,
    frame_opens_prompt,
    main,
    meets_capacity,
    parse_args,
    percentile,
    rss_mib,
    search_capacity,
    sim_rate,
    started_console,
)
from app.schemas import AnswerCreate
from app.vocabulary import vocabulary
from tests.conftest import free_port, wait_for

pytestmark = pytest.mark.fast

FIELDS = (
    "sessions",
    "sim_rate_min",
    "sim_rate_median",
    "answer_ms_p50",
    "answer_ms_p99",
    "status_ms_p99",
    "view_kib_s_per_session",
    "worker_rss_mib_per_session",
    "errors",
    "error_samples",
    "machine",
)


# --- arguments ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--sessions", "0"], "--sessions"),
        (["--sessions", "-3"], "--sessions"),
        (["--sessions", "two"], "--sessions"),
        (["--duration-s", "0"], "--duration-s"),
        (["--duration-s", "nan"], "--duration-s"),
        (["--warmup-s", "-1"], "--warmup-s"),
        (["--query-interval-s", "-5"], "--query-interval-s"),
        (["--max-sessions", "0"], "--max-sessions"),
        (["--base-url", "http://127.0.0.1:8000"], "--admin-token"),
        (["--base-url", "127.0.0.1:8000", "--admin-token", "t"], "--base-url"),
        (["--admin-token", "t"], "--admin-token"),
        (["--pid", "12"], "--pid"),
        (["--base-url", "http://h:1", "--admin-token", "t", "--console-log", "x"], "--console-log"),
        (["--find-capacity", "--sessions", "9", "--max-sessions", "8"], "--sessions"),
        (["--executor", "threads"], "--executor"),
        (["--base-url", "http://h:1", "--admin-token", "t", "--executor", "ray"], "--executor"),
        (["--cpus", "0"], "--cpus"),
        (["--cpus", "4096"], "--cpus"),
        (["--base-url", "http://h:1", "--admin-token", "t", "--cpus", "1"], "--cpus"),
    ],
)
def test_a_bad_argument_is_refused_by_name(
    argv: list[str], named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stopped:
        parse_args(argv)
    assert stopped.value.code == 2
    assert named in capsys.readouterr().err


def test_good_arguments_parse() -> None:
    args = parse_args(
        ["--base-url", "http://h:1", "--admin-token", "t", "--pid", "5", "--pid", "7"]
    )
    assert args.pid == [5, 7] and args.sessions == 3 and args.duration_s == 60.0
    assert parse_args(["--sessions", "4", "--find-capacity"]).find_capacity
    assert parse_args(["--executor", "inprocess"]).executor == "inprocess"
    assert parse_args([]).executor is None  # the environment's PLBA_EXECUTOR


# --- statistics --------------------------------------------------------------------------


def test_percentile_interpolates_between_ranks() -> None:
    assert percentile([], 50) is None
    assert percentile([7.0], 99) == 7.0
    assert percentile([4.0, 1.0, 3.0, 2.0], 50) == 2.5
    assert percentile(list(range(101)), 99) == 99.0
    assert percentile([0.0, 10.0], 99) == pytest.approx(9.9)
    with pytest.raises(ValueError, match="q must lie"):
        percentile([1.0], 101)


def _samples(points: list[tuple[float, float, str]]) -> list[StatusSample]:
    return [StatusSample(t, sim, state, 5.0) for t, sim, state in points]


def test_sim_rate_uses_the_running_polls_inside_the_window() -> None:
    samples = _samples(
        [
            (0.0, 0.0, "running"),  # warm-up: outside
            (10.0, 9.0, "running"),
            (20.0, 18.0, "running"),
            (30.0, 27.5, "running"),
            (35.0, 27.5, "mission_complete"),  # ended: not running
            (50.0, 27.5, "running"),  # after the window
        ]
    )
    assert sim_rate(samples, 10.0, 40.0) == pytest.approx((27.5 - 9.0) / 20.0)
    assert sim_rate(samples, 10.0, 15.0) is None  # one poll only
    assert sim_rate([], 0.0, 1.0) is None


def test_the_capacity_search_doubles_then_bisects() -> None:
    tried: list[int] = []

    def holds(limit: int) -> Callable[[int], bool]:
        def passes(n: int) -> bool:
            tried.append(n)
            return n <= limit

        return passes

    assert search_capacity(holds(6), start=1, limit=128) == 6
    assert tried == [1, 2, 4, 8, 6, 7]
    tried.clear()
    assert search_capacity(holds(0), start=1, limit=128) == 0
    assert search_capacity(holds(2), start=4, limit=128) == 2
    assert search_capacity(holds(500), start=3, limit=20) == 20
    with pytest.raises(ValueError, match="start"):
        search_capacity(holds(1), start=0, limit=5)


def test_capacity_needs_the_rate_the_answers_and_no_errors() -> None:
    good = {"sim_rate_min": 0.97, "answer_ms_p99": 120.0, "errors": 0}
    assert meets_capacity(good)
    assert not meets_capacity({**good, "sim_rate_min": 0.94})
    assert not meets_capacity({**good, "answer_ms_p99": 251.0})
    assert not meets_capacity({**good, "errors": 1})
    assert not meets_capacity({**good, "answer_ms_p99": None})  # nothing answered
    assert not meets_capacity({**good, "sim_rate_min": None})


def test_an_answer_is_one_the_console_accepts() -> None:
    words = Vocabulary.from_json(vocabulary().model_dump())
    rng = random.Random(3)
    for _ in range(200):
        AnswerCreate.model_validate(words.answer(rng))  # raises on anything out of range


def test_memory_counts_a_process_and_its_children() -> None:
    assert rss_mib([2**22 + 12345]) is None  # no such process
    child = subprocess.Popen(["sleep", "30"])
    try:
        wait_for(lambda: child.pid in _children(os.getpid()), timeout_s=10, what="the child")
        alone = rss_mib([child.pid])
        assert alone is not None and alone > 0
        own = rss_mib([os.getpid()])
        assert own is not None and own > alone
    finally:
        child.kill()
        child.wait()


# --- what the load reads from viser --------------------------------------------------------


def test_the_camera_connects_the_client_and_a_prompt_is_seen() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        _camera_and_prompt(server)
    finally:
        server.stop()


def _camera_and_prompt(server: viser.ViserServer) -> None:
    url = f"ws://127.0.0.1:{server.get_port()}"
    protocol = f"viser-v{viser.__version__}"
    decompressor = zstandard.ZstdDecompressor()
    with connect(url, subprotocols=[protocol], open_timeout=30) as ws:  # type: ignore[list-item]
        assert not frame_opens_prompt(ws.recv(timeout=30), decompressor)  # type: ignore[arg-type]
        assert server.get_clients() == {}
        ws.send(camera_message())
        wait_for(lambda: len(server.get_clients()) == 1, timeout_s=30, what="viser's client")
        server.gui.add_markdown("not a prompt")
        deadline = time.monotonic() + 30
        frames = []
        while time.monotonic() < deadline and not frames:
            frames = [ws.recv(timeout=30)]
        assert not frame_opens_prompt(frames[0], decompressor)  # type: ignore[arg-type]
        server.gui.add_modal("How should the swarm behave here?")
        seen = False
        while time.monotonic() < deadline and not seen:
            seen = frame_opens_prompt(ws.recv(timeout=30), decompressor)  # type: ignore[arg-type]
        assert seen
    assert not frame_opens_prompt(b"short", decompressor)
    assert not frame_opens_prompt(bytes(16) + b"not zstd at all", decompressor)


# --- a run -------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_short_run_against_its_own_console(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["--sessions", "2", "--duration-s", "20", "--warmup-s", "5", "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0
    result = json.loads(out[-1])
    for name in FIELDS:
        assert name in result, name
    assert result["sessions"] == 2 and result["console"] == "started"
    assert result["errors"] == 0, result["error_samples"]
    assert result["error_samples"] == []
    for session in result["per_session"]:
        assert session["answers"] >= 1 or session["polls"] >= 1, session
    for name in ("sim_rate_min", "sim_rate_median", "status_ms_p99", "view_kib_s_per_session"):
        assert math.isfinite(result[name]) and result[name] > 0, name
    assert result["sim_rate_min"] <= result["sim_rate_median"]
    assert math.isfinite(result["worker_rss_mib_per_session"])
    for name in ("answer_ms_p50", "answer_ms_p99"):
        assert result[name] is None or (math.isfinite(result[name]) and result[name] > 0)
    assert result["machine"]["cores"] == os.cpu_count()
    assert result["machine"]["load_avg_1m"] >= 0


def test_a_started_console_runs_on_the_cores_it_is_given() -> None:
    first = min(os.sched_getaffinity(0))
    with started_console(max_running=1, executor="inprocess", cpus=1) as console:
        assert os.sched_getaffinity(console.process.pid) == {first}
    with pytest.raises(ValueError, match="cpus"), started_console(max_running=1, cpus=0):
        pass
