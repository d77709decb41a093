"""The forms in Chromium are built from ``GET /api/vocabulary`` (issue #12, §3): the
practice question's sliders and the experimenter's study and pilot forms offer exactly
the labels, ranges and steps the console serves and validates, and the drift points are
gone (the study form refused a time to answer below 1 s that the schema accepts)."""

from __future__ import annotations

from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from tests.browser.conftest import LiveConsole

pytestmark = pytest.mark.browser

WAIT_MS = 120_000

_INPUT = """el => ({label: el.labels[0].textContent, min: Number(el.min), max: Number(el.max),
  step: el.step, value: el.value})"""


def _num(value: float) -> str:
    """``value`` as JavaScript writes it (2147483647, 0.5, 0)."""
    return str(int(value)) if float(value).is_integer() else repr(float(value))


def _vocabulary(console: LiveConsole) -> dict[str, Any]:
    response = httpx.get(f"{console.base_url}/api/vocabulary")
    assert response.status_code == 200
    body: dict[str, Any] = response.json()
    return body


def _log_in(page: Any, console: LiveConsole) -> None:
    page.goto(f"{console.base_url}/admin")
    page.get_by_label("Admin token").fill(console.admin_token)
    page.get_by_role("button", name="Log in").click()


def test_the_practice_question_is_the_served_vocabulary(console: LiveConsole, browser: Any) -> None:
    words = _vocabulary(console)
    study = httpx.post(
        f"{console.base_url}/api/studies",
        json={"name": "words", "config": {"consent_text": "Vocabulary consent."}},
        headers={"Authorization": f"Bearer {console.admin_token}"},
    ).json()
    page = browser.new_page()
    try:
        page.goto(f"{console.base_url}/join/{study['id']}")
        page.get_by_label("I have read the information above").check(timeout=WAIT_MS)
        page.get_by_role("button", name="I agree, continue").click()
        page.get_by_role("heading", name="Practice question").wait_for(timeout=WAIT_MS)
        shown = page.locator("#practice-fields input").evaluate_all(f"els => els.map({_INPUT})")
        scale = words["ratings"]
        expected = [
            {
                "label": r["field_label"],
                "min": scale["low"],
                "max": scale["high"],
                "step": "1",
                "value": str(scale["default"]),
            }
            for r in scale["items"]
        ] + [
            {
                "label": b["field_label"],
                "min": b["low"],
                "max": b["high"],
                "step": _num(b["step"]),
                "value": _num(b["default"]),
            }
            for b in words["behaviours"]
        ]
        assert shown == expected
        assert "Formation (0 column … 1 line abreast)" in [s["label"] for s in shown]
    finally:
        page.close()


def test_the_study_and_pilot_forms_take_the_schemas_bounds(
    console: LiveConsole, browser: Any
) -> None:
    words = _vocabulary(console)
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    try:
        _log_in(page, console)
        page.get_by_role("heading", name="New study").wait_for(timeout=WAIT_MS)
        for form, prefix in (("study_form", "f"), ("pilot_form", "p")):
            for name, bounds in words[form].items():
                field = page.locator(f"#{prefix}-{name}")
                if field.count() == 0:
                    continue  # a field the form does not offer (query_entry_window_s)
                if bounds["type"] == "string":
                    if bounds["max_length"] is not None:
                        assert field.evaluate("el => el.maxLength") == bounds["max_length"]
                    continue
                got = field.evaluate("el => [el.min, el.max, el.step]")
                assert got == [
                    _num(bounds["minimum"]),
                    _num(bounds["maximum"]),
                    "1" if bounds["type"] == "integer" else "any",
                ], (form, name)
        # The scene boxes are the served scene types.
        boxes = page.locator("#scene-boxes input").evaluate_all("els => els.map(e => e.value)")
        assert boxes == [s["name"] for s in words["scene_types"]]
        assert (
            page.locator("#f-consent_text").input_value()
            == (words["study_form"]["consent_text"]["default"])
        )
        # The drift point: the schema takes any time to answer above 0 s (the form said
        # at least 1); 0 itself is refused on the page, named at its field.
        timeout = page.get_by_label("Time to answer")
        timeout.fill("0.5")
        assert timeout.evaluate("el => el.checkValidity()")
        timeout.fill("0")
        page.get_by_label("Name").fill("bounds")
        page.get_by_role("button", name="Save study").click()
        expect(timeout).to_have_attribute("aria-invalid", "true")
        expect(timeout).to_have_accessible_description("Enter a number greater than 0.")
        assert timeout.evaluate("el => document.activeElement === el")
        timeout.fill("0.5")
        page.get_by_role("button", name="Save study").click()
        page.get_by_role("heading", name="bounds").wait_for(timeout=WAIT_MS)
        studies = httpx.get(
            f"{console.base_url}/api/studies",
            headers={"Authorization": f"Bearer {console.admin_token}"},
        ).json()
        assert [s["config"]["query_timeout_s"] for s in studies] == [0.5]
        # The preferences table is headed by the behaviours' labels.
        heads = page.locator("#preferences th").all_inner_texts()
        assert heads[2:] == [b["field_label"] for b in words["behaviours"]]
    finally:
        page.close()
