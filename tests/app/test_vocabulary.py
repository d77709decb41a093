"""One vocabulary (issue #12, §3): the behaviours' names, labels, units, ranges and
steps are written once, in ``sim.behaviour``; ``GET /api/vocabulary`` serves them with
the rating scale and the bounds of the experimenter's forms; the request schemas and the
browser's forms (the question panel among them) read them from there; and the copies that
``models`` and ``db`` must keep (they import nothing of ``sim``) agree with them."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

import models.base
from app.api.ui_schemas import PilotIn
from app.schemas import BehaviourIn, Ratings, SceneType, StudyConfig
from app.vocabulary import field_bounds, vocabulary
from db import Database
from db.codebook import codebook_for
from db.records import BEHAVIOUR_COLUMNS
from sim.behaviour import (
    BEHAVIOUR_NAMES,
    BEHAVIOUR_RANGES,
    BEHAVIOURS,
    DEFAULT,
    FORMATION_PROTOTYPES,
)
from sim.formations import PROTOTYPE_CODES
from sim.site import SCENE_TYPES
from tests.app.test_openapi import assert_documented

pytestmark = pytest.mark.fast

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"


def _served(client: TestClient) -> dict[str, Any]:
    response = client.get("/api/vocabulary")  # no token: the pages read it before a login
    assert response.status_code == 200
    body: dict[str, Any] = response.json()
    return body


def test_the_served_vocabulary_is_the_simulators(client: TestClient) -> None:
    served = _served(client)
    assert_documented(
        client.get("/openapi.json").json(), "GET", "/api/vocabulary", client.get("/api/vocabulary")
    )
    assert [b["name"] for b in served["behaviours"]] == list(BEHAVIOUR_NAMES)
    for word, term in zip(served["behaviours"], BEHAVIOURS, strict=True):
        assert (word["low"], word["high"], word["step"], word["unit"]) == (
            term.low,
            term.high,
            term.step,
            term.unit,
        )
        assert word["label"] == term.label and word["field_label"] == term.field_label
        assert word["default"] == DEFAULT.to_dict()[term.name]
    assert {f["name"]: f["code"] for f in served["formations"]} == PROTOTYPE_CODES
    assert [s["name"] for s in served["scene_types"]] == list(SCENE_TYPES)
    ratings = served["ratings"]
    assert (ratings["low"], ratings["high"], ratings["default"]) == (1, 7, 4)
    assert [r["name"] for r in ratings["items"]] == ["quality", "progress", "safety"]
    assert ratings["items"][0]["field_label"] == "Task quality (1 very poor … 7 excellent)"


def test_the_formation_label_names_the_prototypes_at_its_ends() -> None:
    """The drift of issue #12: the prompt said "1 line", the form "1 line abreast"."""
    (formation,) = [t for t in BEHAVIOURS if t.name == "formation"]
    first, last = FORMATION_PROTOTYPES[0], FORMATION_PROTOTYPES[-1]
    assert (first.code, last.code) == (formation.low, formation.high)
    assert f"0 {first.label} … 1 {last.label}" in formation.label
    assert formation.label == "Formation (0 column … 1 line abreast)"
    codes = [p.code for p in FORMATION_PROTOTYPES]
    assert codes == sorted(codes)


def test_the_request_schemas_validate_the_vocabularys_ranges() -> None:
    schema = BehaviourIn.model_json_schema()["properties"]
    assert list(schema) == list(BEHAVIOUR_NAMES)
    for term in BEHAVIOURS:
        assert (schema[term.name]["minimum"], schema[term.name]["maximum"]) == (term.low, term.high)
        assert term.unit in schema[term.name]["description"]
    assert set(field_bounds(Ratings)) == {r.name for r in vocabulary().ratings.items}
    assert set(SceneType.__args__) == set(SCENE_TYPES)  # type: ignore[attr-defined]


@pytest.mark.parametrize(("form", "model"), [("study_form", StudyConfig), ("pilot_form", PilotIn)])
def test_the_forms_bounds_are_the_schemas(client: TestClient, form: str, model: Any) -> None:
    """The drift of issue #12: the study form allowed min=1 where the schema says > 0."""
    served = _served(client)[form]
    schema = model.model_json_schema()["properties"]
    for name, bounds in served.items():
        if name == "name":
            continue
        prop = schema[name]
        if bounds["exclusive_minimum"]:
            assert bounds["minimum"] == prop["exclusiveMinimum"], name
        elif "minimum" in prop:
            assert bounds["minimum"] == prop["minimum"], name
        assert bounds["maximum"] == prop.get("maximum"), name
    if form == "study_form":
        timeout = served["query_timeout_s"]
        assert (timeout["minimum"], timeout["exclusive_minimum"]) == (0.0, True)
        assert served["speed"]["exclusive_minimum"] and served["speed"]["minimum"] == 0.0
        assert served["name"]["max_length"] == 200
        assert served["consent_text"]["default"] == StudyConfig().consent_text


def test_the_pages_write_no_range_of_their_own() -> None:
    """The forms take their bounds from the vocabulary, so none is written in the pages:
    no min or max on a field of the study or pilot forms, no behaviour range in the JS."""
    admin = (FRONTEND / "admin.html").read_text(encoding="utf-8")
    forms = re.findall(r'<form id="(?:study|pilot)-form".*?</form>', admin, flags=re.S)
    assert len(forms) == 2
    for form in forms:
        assert re.findall(r"\b(?:min|max)=", form) == []
    for script in ("form.js", "admin.js", "join.js", "session.js"):
        text = (FRONTEND / "static" / script).read_text(encoding="utf-8")
        assert "line abreast" not in text and '"inner", "height"' not in text, script
        assert "/api/vocabulary" in text or "vocabulary(" in text, script


def test_models_copy_of_the_ranges_agrees(tmp_path: Path) -> None:
    """``models`` keeps its own ranges for the research harness, which runs without
    ``sim``; the console passes the simulator's (``bounds``)."""
    assert models.base.BEHAVIOUR_NAMES == BEHAVIOUR_NAMES
    assert models.base.BEHAVIOUR_RANGES == BEHAVIOUR_RANGES
    bounds = [BEHAVIOUR_RANGES[n] for n in BEHAVIOUR_NAMES]
    assert models.base.behaviour_prior_sd(bounds) == pytest.approx(models.base.behaviour_prior_sd())
    with pytest.raises(ValueError, match="bounds"):
        models.base.behaviour_prior_sd([[1.0, 0.0]])


def test_the_databases_columns_and_checks_agree(tmp_path: Path) -> None:
    """The behaviour columns are fixed by the migrations (``pref_inner`` …), and the
    feedback table checks the ranges and the rating scale itself."""
    assert BEHAVIOUR_COLUMNS == BEHAVIOUR_NAMES
    database = Database(tmp_path / "plba.sqlite")
    database.migrate()
    try:
        (sql,) = [
            r["sql"]
            for r in database.query("SELECT sql FROM sqlite_master WHERE name = 'feedback'")
        ]
    finally:
        database.close()
    checked = {
        m[0]: (float(m[1]), float(m[2]))
        for m in re.findall(r"pref_(\w+) BETWEEN ([\d.]+) AND ([\d.]+)", sql)
    }
    assert checked == BEHAVIOUR_RANGES
    scale = vocabulary().ratings
    for rating in scale.items:
        assert f"{rating.name} BETWEEN {scale.low} AND {scale.high}" in sql
    decisions = codebook_for({"decisions": ["formation"]})["decisions"]
    assert decisions["formation"]["range"] == "|".join(p.name for p in FORMATION_PROTOTYPES)
    columns = codebook_for({"feedback": [f"pref_{n}" for n in BEHAVIOUR_NAMES]})["feedback"]
    for term in BEHAVIOURS:
        entry = columns[f"pref_{term.name}"]
        assert entry["unit"] == term.unit
        assert entry["range"] == f"{term.low:g}-{term.high:g}"
