"""``PLBA_RAY_SESSION_RESOURCES``: the Ray custom resources the session workers request,
read as JSON at startup; bad JSON, a non-object, a non-positive or non-numeric amount or
one of Ray's own resources is a ValueError naming the setting."""

from __future__ import annotations

import pytest

from app.core.config import Settings

pytestmark = pytest.mark.fast


def test_the_resources_are_read_as_json(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PLBA_RAY_SESSION_RESOURCES", '{"sessions": 1, "fast": 0.25}')
    assert Settings().ray_session_resources == {"sessions": 1.0, "fast": 0.25}


@pytest.mark.parametrize("unset", ["", "  "])
def test_no_resources_by_default_or_when_empty(monkeypatch: pytest.MonkeyPatch, unset: str) -> None:
    monkeypatch.delenv("PLBA_RAY_SESSION_RESOURCES", raising=False)
    assert Settings().ray_session_resources == {}
    monkeypatch.setenv("PLBA_RAY_SESSION_RESOURCES", unset)
    assert Settings().ray_session_resources == {}


@pytest.mark.parametrize(
    ("value", "says"),
    [
        ("{sessions: 1}", "it is not JSON"),
        ('["sessions"]', "must be an object"),
        ('{"sessions": 0}', "must be a positive number"),
        ('{"sessions": -2}', "must be a positive number"),
        ('{"sessions": "1"}', "must be a number"),
        ('{"sessions": true}', "must be a number"),
        ('{"CPU": 1}', "one of Ray's own resources"),
    ],
)
def test_bad_resources_are_refused_naming_the_setting(
    monkeypatch: pytest.MonkeyPatch, value: str, says: str
) -> None:
    monkeypatch.setenv("PLBA_RAY_SESSION_RESOURCES", value)
    with pytest.raises(ValueError, match="PLBA_RAY_SESSION_RESOURCES") as raised:
        Settings()
    assert says in str(raised.value)


def test_the_executor_refuses_bad_resources_before_it_starts_ray() -> None:
    from app.services.ray_sessions import RaySessions

    with pytest.raises(ValueError, match=r"resources\['sessions'\] must be a positive number"):
        RaySessions(resources={"sessions": 0.0})
