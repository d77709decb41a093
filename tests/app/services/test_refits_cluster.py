"""Fits placed on the second node of a two-node Ray cluster on this machine
(:mod:`tests.ray_cluster`) run there (the population GP's first fit and its refit),
and the front installs them."""

from __future__ import annotations

import os

import pytest

from app.services.refits import RayFits
from db import Database
from tests.app.services.test_refits import (  # noqa: F401 (database: the fixture)
    REFIT_EVERY,
    database,
    learner,
    refits,
    released,
    teach,
)
from tests.ray_cluster import RayCluster, connected, ray_cluster  # noqa: F401

pytestmark = pytest.mark.slow


def test_a_refit_placed_on_the_second_node_runs_there(
    ray_cluster: RayCluster,  # noqa: F811
    database: Database,  # noqa: F811
) -> None:
    with connected(ray_cluster):
        second, head = ray_cluster.node_id("second"), ray_cluster.node_id("head")
        on_second = released(RayFits(resources={"second": 0.5}))
        model = learner(database, on_second)
        teach(model, 2 * REFIT_EVERY)
    # the population GP's first fit and its refit, both on the second node
    assert [f.node for f in on_second.fitted] == [second, second]
    assert second != head
    assert all(f.pid != os.getpid() for f in on_second.fitted)
    [row] = refits(database)
    assert model.version == row["id"]
