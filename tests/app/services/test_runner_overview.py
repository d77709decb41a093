"""A mission's failure, as the experimenter's dashboard shows it (the overview JSON)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from app.services.learner import StudyLearner
from tests.app.conftest import (
    ADMIN_HEADERS,
    create_session,
    create_study,
    make_client,
    start_session,
    wait_for,
)

pytestmark = pytest.mark.fast


def test_the_overview_counts_failures_and_names_the_latest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(self: StudyLearner, *args: Any, **kwargs: Any) -> None:
        raise KeyError("no model for this scene")

    monkeypatch.setattr(StudyLearner, "predict", broken)
    with make_client(tmp_path) as client:
        study_id = create_study(client)
        failed, auth = create_session(client, study_id, participant_label="failed")
        create_session(client, study_id, participant_label="fine")
        start_session(client, failed, auth)

        def rows() -> dict[str, dict[str, Any]] | None:
            body = client.get(
                f"/api/admin/studies/{study_id}/overview", headers=ADMIN_HEADERS
            ).json()
            by_label = {s["participant_label"]: s for s in body["sessions"]}
            return by_label if by_label["failed"]["state"] == "aborted" else None

        sessions = wait_for(rows, what="the failed session in the overview")
    assert sessions["failed"]["failures"] == 1
    (latest,) = sessions["failed"]["latest_failures"]
    assert (latest["kind"], latest["error"]) == ("mission_failed", "KeyError")
    assert "no model for this scene" in latest["message"] and latest["at"]
    assert (sessions["fine"]["failures"], sessions["fine"]["latest_failures"]) == (0, [])
