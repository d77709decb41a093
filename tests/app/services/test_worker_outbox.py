"""A session worker's outbox and requests, without Ray: items are numbered in order and
leave only once acknowledged; a request waits for its reply, and a stopping mission stops
waiting; the runner ends a mission stopped that way as stopped, not failed."""

from __future__ import annotations

import threading
import time

import pytest

from app.services.types import MissionStopping
from app.services.worker import Outbox, OutboxSink, RemoteFailure, Requests
from sim.behaviour import Behaviour

pytestmark = pytest.mark.fast


def test_items_are_numbered_in_order_and_leave_only_once_acknowledged() -> None:
    outbox = Outbox()
    assert [outbox.put("event", "a", {}), outbox.put("event", "b", {})] == [1, 2]
    assert [i[0] for i in outbox.take(0, 0.0)] == [1, 2]
    assert [i[0] for i in outbox.take(0, 0.0)] == [1, 2], "nothing acknowledged: kept"
    outbox.put("flush", [], 3.0)
    assert [i[0] for i in outbox.take(1, 0.0)] == [2, 3]
    assert [(n, kind) for n, kind, _ in outbox.take(3, 0.0)] == []
    assert len(outbox) == 0


def test_a_drain_waits_for_an_item_and_returns_as_soon_as_one_is_there() -> None:
    outbox = Outbox()
    started = time.monotonic()
    assert outbox.take(0, 0.05) == []
    assert time.monotonic() - started >= 0.04
    threading.Timer(0.05, outbox.put, args=("open_query", {"query_id": "q1"})).start()
    started = time.monotonic()
    items = outbox.take(0, 30.0)
    assert [kind for _, kind, _ in items] == ["open_query"]
    assert time.monotonic() - started < 10.0


def test_rows_nobody_waits_for_travel_in_batches_with_the_next_urgent_item() -> None:
    outbox = Outbox()
    outbox.put("decision", {}, [], None)
    outbox.put("flush", [], 1.0)
    started = time.monotonic()
    assert [kind for _, kind, _ in outbox.take(0, 0.2)] == ["decision", "flush"]
    assert time.monotonic() - started >= 0.15, "lazy rows alone do not end the wait"
    threading.Timer(0.05, outbox.put, args=("request", 1, "predict", ())).start()
    started = time.monotonic()
    items = outbox.take(0, 30.0)
    assert [kind for _, kind, _ in items] == ["decision", "flush", "request"]
    assert time.monotonic() - started < 10.0
    assert [kind for _, kind, _ in outbox.take(3, 0.0)] == [], "all acknowledged"


def _reply(outbox: Outbox, requests: Requests, name: str, ok: bool, value: object) -> None:
    """Answer the request ``name`` as the console does, once it is in the outbox."""
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        found = [i for i in outbox.take(0, 0.05) if i[1] == "request" and i[2][1] == name]
        if found:
            requests.deliver(found[-1][2][0], ok, value)
            return
        time.sleep(0.01)


def test_a_request_waits_for_the_consoles_reply() -> None:
    outbox, stopping = Outbox(), threading.Event()
    requests = Requests(outbox, stopping)
    answer = Behaviour(10.0, 25.0, 5.0, 6.0, 0.7)
    replier = threading.Thread(target=_reply, args=(outbox, requests, "close_query", True, answer))
    replier.start()
    sink = OutboxSink(outbox, requests)
    assert sink.close_query("q1", withdraw=False) == answer
    replier.join()
    (_, kind, (_, name, args)) = outbox.take(0, 0.0)[0]
    assert (kind, name, args) == ("request", "close_query", ("q1", False))


def test_a_failed_request_raises_with_the_consoles_reason() -> None:
    outbox = Outbox()
    requests = Requests(outbox, threading.Event())
    replier = threading.Thread(
        target=_reply, args=(outbox, requests, "predict", False, "KeyError: 'park'")
    )
    replier.start()
    with pytest.raises(RemoteFailure, match="KeyError"):
        requests.ask("predict", [0.0], "park")
    replier.join()


def test_a_stopping_mission_stops_waiting_for_a_prediction() -> None:
    outbox, stopping = Outbox(), threading.Event()
    requests = Requests(outbox, stopping)
    threading.Timer(0.05, stopping.set).start()
    with pytest.raises(MissionStopping):
        requests.ask("predict", [0.0], "park")
    # closing a question is waited for even while stopping (its answer may be stored)
    replier = threading.Thread(target=_reply, args=(outbox, requests, "close_query", True, None))
    replier.start()
    assert requests.ask("close_query", "q1", True, stoppable=False) is None
    replier.join()
