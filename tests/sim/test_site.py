"""The flood site generator."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.site import SCENE_TYPES, generate_site

pytestmark = pytest.mark.fast


def test_site_has_all_scene_types_and_classes() -> None:
    site = generate_site(0)
    assert sorted({t.scene for t in site.scenes}) == sorted(SCENE_TYPES)
    kinds = {b.kind for b in site.bodies}
    assert {"building", "trunk", "canopy", "bridge", "debris"} <= kinds
    assert site.victims_m.shape[1] == 3 and len(site.victims_m) >= 8
    assert site.size_m == 400.0 and site.water_level_m > 0.0
    for b in site.bodies:
        if b.shape == "box":
            assert np.all(b.half_extents_m > 0)
        else:
            assert b.radius_m > 0 and b.height_m > 0


def test_scene_at_matches_tiles() -> None:
    site = generate_site(5)
    for tile in site.scenes:
        x0, y0, x1, y1 = tile.rect_m
        assert site.scene_at(((x0 + x1) / 2, (y0 + y1) / 2)) == tile.scene
    with pytest.raises(ValueError):
        site.scene_at((float("nan"), 1.0))


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000))
def test_same_seed_same_site(seed: int) -> None:
    a, b = generate_site(seed), generate_site(seed)
    assert [t.scene for t in a.scenes] == [t.scene for t in b.scenes]
    assert len(a.bodies) == len(b.bodies)
    for x, y in zip(a.bodies, b.bodies, strict=True):
        assert x.kind == y.kind and x.shape == y.shape
        np.testing.assert_array_equal(x.center_m, y.center_m)
    np.testing.assert_array_equal(a.victims_m, b.victims_m)


def test_scene_subset_and_bad_input() -> None:
    site = generate_site(1, scene_types=("forest",))
    assert {t.scene for t in site.scenes} == {"forest"}
    with pytest.raises(ValueError, match="unknown"):
        generate_site(1, scene_types=("desert",))
    with pytest.raises(ValueError):
        generate_site(1, scene_types=())
    with pytest.raises(ValueError):
        generate_site(1, size_m=10.0)
