"""A yoked session replays the times its plba partner was asked at."""

from __future__ import annotations

import pytest

from db import Database, records
from db import live_loop as store
from tests.db.conftest import open_query, study_database

pytestmark = pytest.mark.fast


@pytest.fixture
def db() -> Database:
    return study_database()


def _session(db: Database, n: int, conditions: list[str]) -> str:
    session_id = f"s{n}"
    records.create_session_in_turn(
        db,
        session_id=session_id,
        participant_id=f"p{n}",
        study_id="st1",
        participant_label=None,
        conditions=conditions,
        seed=0,
        token_hash=f"h{n}",
    )
    return session_id


def _decision(db: Database, session_id: str, idx: int, segment: int) -> None:
    store.add_decision(
        db,
        session_id,
        {
            "idx": idx,
            "sim_time_s": float(idx),
            "scene": "park",
            "descriptors": [0.0],
            "features": [0.0],
            "pred": (8.0, 20.0, 4.0, 5.0, 0.5),
            "var": (1.0,) * 5,
            "var_norm_max": 1.0,
            "asked": True,
            "held": True,
            "segment_idx": segment,
            "adj": (8.0, 20.0, 4.0, 5.0, 0.5),
            "formation": "wedge",
            "loss": None,
            "region_area_m2": 1.0,
        },
    )


def test_partner_of_the_same_rank_then_the_latest_ended(db: Database) -> None:
    conditions = ["plba", "fixed"]
    plba, fixed = _session(db, 0, conditions), _session(db, 1, conditions)
    assert store.yoked_schedule(db, "st1", fixed) is None  # no plba session has ended
    records.set_session_state(db, plba, "running")
    for idx, segment in ((3, 1), (20, 4)):
        _decision(db, plba, idx, segment)
    open_query(db, "q1", plba)
    open_query(db, "q2", plba)
    with db.transaction() as tx:
        tx.execute("UPDATE queries SET decision_idx = 20, sim_time_s = 20.0 WHERE id = 'q2'")
        tx.execute("UPDATE queries SET decision_idx = 3, sim_time_s = 3.0 WHERE id = 'q1'")
    assert store.yoked_schedule(db, "st1", fixed) is None  # the partner still runs
    records.set_session_state(db, plba, "finished")
    assert store.yoked_schedule(db, "st1", fixed) == (3.0, 20.0)
    # the second fixed session's partner (the second plba one) has not ended: the latest
    _session(db, 2, conditions)
    later_fixed = _session(db, 3, conditions)
    assert store.yoked_schedule(db, "st1", later_fixed) == (3.0, 20.0)
