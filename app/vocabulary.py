"""The words and bounds of the console's forms, as one document (``GET /api/vocabulary``).

The behaviours come from :mod:`sim.behaviour` (names, labels, units, ranges, slider
steps, the starting behaviour, the formation prototypes); the rating scale and the
bounds of the experimenter's study and pilot forms come from the request schemas that
validate them (:class:`app.schemas.Ratings`, :class:`app.schemas.StudyConfig`,
:class:`app.api.ui_schemas.PilotIn`), so a form offers exactly what the server accepts.
The participant's question panel and practice question and the dashboard
(``frontend/static/session.js``, ``form.js``, ``admin.js``) are built from the served
document.

Use::

    from app.vocabulary import vocabulary
    terms = vocabulary().behaviours  # [BehaviourWord(name="inner", low=2.0, ...), ...]
"""

from __future__ import annotations

from functools import cache
from typing import Any, Final, Literal

from pydantic import BaseModel, Field

from app.api.ui_schemas import PilotIn
from app.schemas import Ratings, StudyConfig, StudyCreate
from sim.behaviour import BEHAVIOURS, DEFAULT, FORMATION_PROTOTYPES
from sim.formations import prototype_offsets
from sim.site import SCENE_TYPES

RATING_LABELS: Final[dict[str, str]] = {
    "quality": "Task quality",
    "progress": "Task progress",
    "safety": "Robot safety",
}
"""What each rating of :class:`app.schemas.Ratings` is called, in the prompt's order."""

RATING_WORDS: Final[dict[int, str]] = {1: "very poor", 4: "acceptable", 7: "excellent"}
"""The words anchoring the rating scale; its ends are the ends of the scale."""


class BehaviourWord(BaseModel):
    """One behaviour (``sim.behaviour.BehaviourTerm``) as a form shows it."""

    name: str
    label: str = Field(description="what a form calls it, without its unit")
    field_label: str = Field(description="the label with its unit, as a slider shows it")
    unit: str = Field(description="m, m/s, or code (the formation code)")
    low: float
    high: float
    step: float = Field(description="a slider's step, in the unit")
    default: float = Field(description="the behaviour a mission starts with")
    meaning: str


class FormationWord(BaseModel):
    name: str
    label: str
    code: float = Field(description="the prototype's value of the formation behaviour")
    picture: list[tuple[float, float]] = Field(
        description="where five drones sit in it (unit spacing, centred; x ahead, y left): "
        "what the participant's formation pictures draw"
    )


class RatingWord(BaseModel):
    name: str
    label: str
    field_label: str = Field(description="the label with the ends of the scale")


class RatingScale(BaseModel):
    low: int
    high: int
    default: int = Field(description="where a rating slider starts (the middle)")
    anchors: str = Field(description="the words of the scale, e.g. 1 = very poor … 7 = excellent")
    items: list[RatingWord]


class SceneWord(BaseModel):
    name: str
    label: str


class FieldBounds(BaseModel):
    """What a request field accepts, from its JSON Schema."""

    type: Literal["integer", "number", "string"]
    minimum: float | None = None
    exclusive_minimum: bool = Field(
        default=False, description="true when the value must be greater than minimum"
    )
    maximum: float | None = None
    max_length: int | None = None
    default: float | str | None = Field(
        default=None, description="the server's default; null when it computes one"
    )


class Vocabulary(BaseModel):
    """The console's vocabulary: what things are called and which values are accepted."""

    behaviours: list[BehaviourWord] = Field(description="in the column order of every array")
    formations: list[FormationWord] = Field(description="in order of their code")
    ratings: RatingScale
    scene_types: list[SceneWord]
    study_form: dict[str, FieldBounds] = Field(
        description="the study's name and every scalar field of its configuration"
    )
    pilot_form: dict[str, FieldBounds]


def field_bounds(model: type[BaseModel]) -> dict[str, FieldBounds]:
    """The scalar fields of ``model`` (numbers and strings, nullable or not) and what
    its validation accepts, read from its JSON Schema."""
    out: dict[str, FieldBounds] = {}
    for name, prop in model.model_json_schema()["properties"].items():
        typed = [p for p in prop.get("anyOf", [prop]) if p.get("type") != "null"]
        if len(typed) != 1 or typed[0].get("type") not in ("integer", "number", "string"):
            continue
        spec: dict[str, Any] = typed[0]
        exclusive = "exclusiveMinimum" in spec
        out[name] = FieldBounds(
            type=spec["type"],
            minimum=spec.get("exclusiveMinimum", spec.get("minimum")),
            exclusive_minimum=exclusive,
            maximum=spec.get("maximum"),
            max_length=spec.get("maxLength"),
            default=prop.get("default"),
        )
    return out


def rating_scale() -> tuple[int, int]:
    """``(low, high)`` of every rating, as :class:`app.schemas.Ratings` validates them."""
    bounds = field_bounds(Ratings)
    if sorted(bounds) != sorted(RATING_LABELS):
        raise RuntimeError(f"RATING_LABELS names {sorted(RATING_LABELS)}, Ratings {sorted(bounds)}")
    ends = {(b.minimum, b.maximum) for b in bounds.values()}
    if len(ends) != 1:
        raise RuntimeError(f"the ratings have different scales: {ends}")
    low, high = ends.pop()
    assert low is not None and high is not None
    return int(low), int(high)


@cache
def vocabulary() -> Vocabulary:
    """The document ``GET /api/vocabulary`` serves (built once)."""
    low, high = rating_scale()
    ends = f"{low} {RATING_WORDS[low]} … {high} {RATING_WORDS[high]}"
    defaults = DEFAULT.to_dict()
    return Vocabulary(
        behaviours=[
            BehaviourWord(
                name=t.name,
                label=t.label,
                field_label=t.field_label,
                unit=t.unit,
                low=t.low,
                high=t.high,
                step=t.step,
                default=defaults[t.name],
                meaning=t.meaning,
            )
            for t in BEHAVIOURS
        ],
        formations=[
            FormationWord(
                name=p.name,
                label=p.label,
                code=p.code,
                picture=[(float(x), float(y)) for x, y in prototype_offsets(p.name, 5)],
            )
            for p in FORMATION_PROTOTYPES
        ],
        ratings=RatingScale(
            low=low,
            high=high,
            default=(low + high) // 2,
            anchors=" … ".join(f"{k} = {w}" for k, w in sorted(RATING_WORDS.items())),
            items=[
                RatingWord(name=k, label=v, field_label=f"{v} ({ends})")
                for k, v in RATING_LABELS.items()
            ],
        ),
        scene_types=[SceneWord(name=s, label=s.replace("_", " ")) for s in SCENE_TYPES],
        study_form={
            "name": field_bounds(StudyCreate)["name"],
            **field_bounds(StudyConfig),
        },
        pilot_form=field_bounds(PilotIn),
    )
