"""The composition root: :func:`app.main.create_app` builds its sessions from the
services it is handed (issue #12)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from app.schemas import StudyConfig
from app.services.launch import HEADLESS
from app.services.learner import StudyLearner
from db import Database
from db import live_loop as store
from models import PreferenceGP
from sim.behaviour import RANGE_HIGH, RANGE_LOW
from tests.app.conftest import (
    ADMIN_HEADERS,
    VALID_ANSWER,
    create_study,
    settings_for,
    started_session,
    wait_for,
    wait_pending,
)

pytestmark = pytest.mark.slow

TINY_AFTER_ROWS = 2
"""The tiny preset learns its population's hyperparameters from two answers (the
console's from 40)."""


def tiny_learner(
    database: Database, study_id: str, condition: str, config: StudyConfig
) -> StudyLearner:
    """A learner whose population GP fits in a few iterations on a few inducing points."""
    bounds = np.c_[RANGE_LOW, RANGE_HIGH]
    return StudyLearner(
        database,
        study_id,
        condition,
        learn_after_rows=TINY_AFTER_ROWS,
        population=lambda kind, seed: PreferenceGP(
            seed=seed, iterations=5, num_inducing=8, output_bounds=bounds
        ),
    )


def test_create_app_builds_its_learners_with_the_model_preset_it_is_given(
    tmp_path: Path,
) -> None:
    app = create_app(settings_for(tmp_path), services=replace(HEADLESS, learner=tiny_learner))
    with TestClient(app) as client:
        study_id = create_study(client, conditions=["plba"])
        for _ in range(TINY_AFTER_ROWS):
            session_id, auth = started_session(client, study_id)
            query = wait_pending(client, session_id, auth)
            answer = client.post(
                f"/api/sessions/{session_id}/queries/{query['query_id']}/answer",
                json=VALID_ANSWER,
                headers=auth,
            )
            assert answer.status_code == 201, answer.text
            assert client.post(f"/api/sessions/{session_id}/finish", headers=auth).is_success
        database = app.state.plba.database
        # The ended sessions' answers join the population, which the tiny preset fits
        # and checkpoints at once (the console's would wait for 40 answers).
        (fit,) = wait_for(
            lambda: store.model_checkpoints(database, study_id, "plba"), what="the fit"
        )
        assert fit["kind"] == "fit" and fit["population_rows"] == TINY_AFTER_ROWS
        learning = client.get(f"/api/admin/studies/{study_id}/learning", headers=ADMIN_HEADERS)
        versions = [(v["kind"], v["num_data"]) for v in learning.json()["versions"]]
        assert ("fit", TINY_AFTER_ROWS) in versions
        assert app.state.plba.manager.viewer_port(session_id) is None  # HEADLESS: no viewer
