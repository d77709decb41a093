"""A whole scripted session in-process, against the app with its lifespan running."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.bot import BotConfig, run_bot
from tests.app.conftest import ADMIN, create_study

pytestmark = pytest.mark.fast


def test_bot_session_completes_without_errors(client: TestClient) -> None:
    study_id = create_study(client)
    config = BotConfig(
        base_url="http://testserver",
        admin_token=ADMIN,
        study_id=study_id,
        speed=40.0,
        max_queries=3,
        poll_s=0.05,
        max_wall_s=300.0,
        seed=1,
    )
    result = run_bot(config, 0, client=client)
    assert result.errors == []
    assert result.answered == 3
    assert result.completion_code is not None
    database = client.app.state.plba.database  # type: ignore[attr-defined]
    assert len(database.query("SELECT * FROM feedback")) == 3
    versions = database.query("SELECT * FROM model_versions WHERE study_id = ?", (study_id,))
    assert versions, "answers retrain the study's model"
    assert database.query("SELECT COUNT(*) AS n FROM decisions")[0]["n"] > 0
    assert database.query("SELECT COUNT(*) AS n FROM trajectories")[0]["n"] > 0
    metrics = database.query("SELECT payload FROM events WHERE kind = 'mission_metrics'")
    assert len(metrics) == 1 and '"collisions": 0' in metrics[0]["payload"]
