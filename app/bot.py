"""``python -m app.bot``: scripted participants against a running console.

Each bot creates a session (admin token), starts its mission
(``POST /api/sessions/{id}/start``), answers every pending query over REST
with a simulated participant's noisy preference and ratings
(:mod:`models.participants`), finishes, and the run prints one JSON line:
``{"sessions": …, "answered": …, "expired": …, "errors": …}``.

With ``--pilot`` (and always in a pilot run started from the dashboard) the bots'
sessions are created as pilot sessions (``"pilot": true``, which only the admin
token can ask for): their answers are stored and exported, marked, but train no
model and do not move the real participants' condition turn.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np

from models.participants import Population
from sim.behaviour import BEHAVIOUR_NAMES, RANGE_HIGH, RANGE_LOW

logger = logging.getLogger("app.bot")


@dataclass
class BotResult:
    answered: int = 0
    expired: int = 0
    errors: list[str] = field(default_factory=list)
    completion_code: str | None = None


@dataclass(frozen=True)
class BotConfig:
    base_url: str
    admin_token: str
    study_id: str
    speed: float
    max_queries: int
    poll_s: float
    max_wall_s: float
    seed: int
    pilot: bool = False


def _first_study(client: httpx.Client, admin_token: str) -> str:
    response = client.get("/api/studies", headers={"Authorization": f"Bearer {admin_token}"})
    response.raise_for_status()
    studies = response.json()
    if not studies:
        raise SystemExit("the console has no study; create one or pass --study-id")
    return str(studies[0]["id"])


def run_bot(config: BotConfig, index: int, client: httpx.Client | None = None) -> BotResult:
    """One scripted participant's whole session.

    Args:
        config: where and how to run.
        index: the bot's number (picks its simulated participant).
        client: an HTTP client for ``config.base_url``; one is made when None.
    """
    if client is None:
        with httpx.Client(base_url=config.base_url, timeout=30.0) as own:
            return _session(config, index, own)
    return _session(config, index, client)


def _session(config: BotConfig, index: int, client: httpx.Client) -> BotResult:
    result = BotResult()
    rng = np.random.default_rng(config.seed + index)
    population = Population.sample(size=max(index + 1, 20), seed=config.seed)
    participant = population[index % len(population)]
    admin = {"Authorization": f"Bearer {config.admin_token}"}
    created = client.post(
        "/api/sessions",
        json={
            "study_id": config.study_id,
            "participant_label": f"bot-{index}",
            "speed": config.speed,
            "pilot": config.pilot,
        },
        headers=admin,
    )
    if created.status_code != 201:
        result.errors.append(f"create session: {created.status_code} {created.text}")
        return result
    session_id = created.json()["session_id"]
    auth = {"Authorization": f"Bearer {created.json()['token']}"}
    start = client.post(f"/api/sessions/{session_id}/start", headers=auth)
    if start.status_code != 200:
        result.errors.append(f"start: {start.status_code} {start.text}")
    started = time.monotonic()
    while start.status_code == 200 and time.monotonic() - started < config.max_wall_s:
        status = client.get(f"/api/sessions/{session_id}", headers=auth)
        if status.status_code != 200:
            result.errors.append(f"session status: {status.status_code}")
            break
        state = status.json()
        if state.get("awaiting_view"):
            # the bot follows the session over REST: that is its view of the scene
            client.post(
                f"/api/sessions/{session_id}/events", json={"kind": "view_shown"}, headers=auth
            )
        result.expired = int(state["queries_expired"])
        if state["state"] not in ("created", "running") or result.answered >= config.max_queries:
            break
        pending = client.get(f"/api/sessions/{session_id}/queries/pending", headers=auth)
        if pending.status_code == 204:
            time.sleep(config.poll_s)
            continue
        if pending.status_code != 200:
            result.errors.append(f"pending query: {pending.status_code}")
            break
        query = pending.json()
        result.answered += _answer(client, session_id, query, participant, rng, auth, result)
    finished = client.post(f"/api/sessions/{session_id}/finish", headers=auth)
    if finished.status_code != 200:
        result.errors.append(f"finish: {finished.status_code} {finished.text}")
    else:
        result.completion_code = finished.json()["completion_code"]
    final = client.get(f"/api/sessions/{session_id}", headers=auth)
    if final.status_code == 200:
        result.expired = int(final.json()["queries_expired"])
    return result


def _answer(
    client: httpx.Client,
    session_id: str,
    query: dict[str, Any],
    participant: Any,
    rng: np.random.Generator,
    auth: dict[str, str],
    result: BotResult,
) -> int:
    scene = str(query["scene"])
    current = np.array([query["current"][n] for n in BEHAVIOUR_NAMES])
    preferred = np.clip(participant.answer(scene, rng), RANGE_LOW, RANGE_HIGH)
    ratings = participant.rate(scene, current, rng)
    response = client.post(
        f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
        json={
            "ratings": {k: int(v) for k, v in ratings.items()},
            "preferred": {n: float(v) for n, v in zip(BEHAVIOUR_NAMES, preferred, strict=True)},
        },
        headers=auth,
    )
    if response.status_code == 201:
        return 1
    if response.status_code != 409:  # 409: it expired just before the answer; not an error
        result.errors.append(f"answer: {response.status_code} {response.text}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Scripted participants against a console.")
    parser.add_argument("--base-url", default="http://127.0.0.1:8000")
    parser.add_argument("--admin-token", required=True)
    parser.add_argument("--study-id", default=None, help="default: the first study")
    parser.add_argument("--sessions", type=int, default=1)
    parser.add_argument("--speed", type=float, default=20.0)
    parser.add_argument("--max-queries", type=int, default=5)
    parser.add_argument("--poll-s", type=float, default=0.1)
    parser.add_argument("--max-wall-s", type=float, default=600.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--pilot",
        action="store_true",
        help="create pilot sessions: stored and exported, marked, but they train no model "
        "and take no turn in the real participants' condition assignment",
    )
    args = parser.parse_args(argv)
    for name in ("sessions", "max_queries"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')} must be >= 0")
    if args.speed <= 0:
        parser.error("--speed must be > 0")
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    with httpx.Client(base_url=args.base_url, timeout=30.0) as client:
        study_id = args.study_id or _first_study(client, args.admin_token)
    config = BotConfig(
        args.base_url,
        args.admin_token,
        study_id,
        args.speed,
        args.max_queries,
        args.poll_s,
        args.max_wall_s,
        args.seed,
        args.pilot,
    )
    results: list[BotResult] = [BotResult() for _ in range(args.sessions)]

    def work(i: int) -> None:
        try:
            results[i] = run_bot(config, i)
        except (httpx.HTTPError, KeyError, ValueError) as exc:
            results[i] = BotResult(errors=[f"{type(exc).__name__}: {exc}"])

    threads = [threading.Thread(target=work, args=(i,)) for i in range(args.sessions)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for i, r in enumerate(results):
        for error in r.errors:
            print(f"bot {i}: {error}", file=sys.stderr)
    summary = {
        "sessions": sum(1 for r in results if r.completion_code is not None),
        "answered": sum(r.answered for r in results),
        "expired": sum(r.expired for r in results),
        "errors": sum(len(r.errors) for r in results),
    }
    print(json.dumps(summary))
    return 0 if summary["errors"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
