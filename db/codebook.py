"""The codebook of the exported dataset: every column's meaning, unit and range."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Final, NotRequired, TypedDict


class Element(TypedDict):
    """One entry of a JSON-list column (``features``, ``descriptors``)."""

    name: str
    unit: str
    meaning: str


class IndexedElement(Element):
    index: int
    """Position in the list, from 0."""


class Column(TypedDict):
    meaning: str
    unit: str
    range: str
    elements: NotRequired[list[IndexedElement]]
    """A JSON-list column's entries, in the list's order."""


VECTOR_COLUMNS: Final = ("features", "descriptors")
"""The JSON-list columns (of ``decisions`` and ``queries``) whose entries the codebook
names when the exporter is given them (:func:`codebook_for`)."""


def _c(meaning: str, unit: str = "-", range_: str = "-") -> Column:
    return {"meaning": meaning, "unit": unit, "range": range_}


_BEHAVIOUR: Final[dict[str, tuple[str, str, str]]] = {
    "inner": ("minimal distance between drones", "m", "2-25"),
    "height": ("flying height above ground", "m", "5-80"),
    "speed": ("flying-speed cap", "m/s", "0.5-12"),
    "safety": ("minimal distance between drones and obstacles", "m", "1-15"),
    "formation": ("formation code, 0 column ... 1 line abreast", "code", "0-1"),
}


def _behaviour(prefix: str, what: str, squared: bool = False) -> dict[str, Column]:
    return {
        f"{prefix}_{name}": _c(
            f"{what}: {meaning}", f"({unit})^2" if squared else unit, ">=0" if squared else rng
        )
        for name, (meaning, unit, rng) in _BEHAVIOUR.items()
    }


_ISO = "ISO 8601 UTC"
_COMMON: Final[dict[str, Column]] = {
    "id": _c("row identifier"),
    "study_id": _c("study identifier"),
    "session_id": _c("session identifier"),
    "participant_id": _c("participant identifier (pseudonymous)"),
    "participant_label": _c("pseudonymous participant label given at join (e.g. Prolific id)"),
    "created_at": _c("when the row was created", _ISO),
    "sim_time_s": _c("simulated mission time", "s", ">=0"),
    "scene": _c(
        "scene type under the swarm",
        "-",
        "narrow_street|city_block|bridge|river|lake|park|forest|county",
    ),
    "condition": _c("study condition of the session"),
    "model_version": _c(
        "the model that made the prediction: id of its model_versions row (the fit or "
        "refit whose population model served, updated online since); empty for the prior "
        "(before the population model is learned) and for conditions without a model "
        "(fixed, last_answer)",
        "-",
        "model_versions.id or empty",
    ),
    "pilot": _c(
        "pilot session (the experimenter's scripted participant, app.bot): trained no "
        "model and counted in no condition assignment; drop these rows for analysis",
        "bool",
        "0|1",
    ),
    "demo": _c(
        "demo session: made by `python -m app` (make run) in the demo study for the "
        "participant link it prints; nobody consented to it. Left out of the export (with "
        "its participant, rows and events) unless include_demo=true",
        "bool",
        "0|1",
    ),
}

TABLES: Final[dict[str, dict[str, Column]]] = {
    "studies": {
        "name": _c("study name"),
        "config": _c("study configuration (JSON)"),
    },
    "participants": {
        "label": _c("pseudonymous participant label"),
        "consent_at": _c("when consent was given", _ISO),
        "declined_at": _c("when consent was declined", _ISO),
        "withdrawn": _c("participant withdrawn", "bool", "0|1"),
    },
    "sessions": {
        "seed": _c("site and mission seed", "-", "integer"),
        "coverage_pct": _c(
            "share of the site seen by a drone's camera footprint, when the mission last "
            "ended or stopped (its latest mission_metrics event); empty when it never did",
            "%",
            "0-100 or empty",
        ),
        "victims_detected": _c("victims found by then (as coverage_pct)", "-", ">=0 or empty"),
        "victims_total": _c("victims on the site (as coverage_pct)", "-", ">=0 or empty"),
        "collisions": _c(
            "contact onsets between a drone and anything by then (as coverage_pct)",
            "-",
            ">=0 or empty",
        ),
        "metrics_sim_time_s": _c(
            "simulated mission time at which coverage_pct, victims_detected and collisions "
            "were taken",
            "s",
            ">=0 or empty",
        ),
        "state": _c("session state", "-", "created|running|mission_complete|finished|aborted"),
        "completion_code": _c("completion code shown at debrief"),
        "started_at": _c("when the mission started", _ISO),
        "finished_at": _c("when the session finished", _ISO),
    },
    "decisions": {
        "idx": _c("decision point number within the session", "-", ">=0"),
        "features": _c(
            "swarm-state features at the decision point, for analysis only (JSON list; "
            "`elements` names its entries in order, with their units)"
        ),
        "descriptors": _c(
            "place descriptors x at the decision point, the model's inputs (JSON list, each "
            "entry standardised with the site-wide mean and spread; `elements` names its "
            "entries in order, with the unit of the value before standardising)",
            "z-score",
        ),
        "segment_idx": _c(
            "running number of the scene segment (a stretch of flight over one scene type)",
            "-",
            ">=0 or empty",
        ),
        "target_held": _c(
            "whether the behaviour asked of the swarm was an answer held for the rest of its "
            "scene segment (and at least the study's answer_hold_min_s) rather than the "
            "prediction",
            "bool",
            "0|1",
        ),
        **_behaviour("pred", "predicted preference H"),
        **_behaviour("var", "epistemic variance of the prediction", squared=True),
        "var_norm_max": _c(
            "largest squared uncertainty over behaviours (link-space epistemic variance over "
            "that of a uniform preference)",
            "-",
            "0-3",
        ),
        "asked": _c("whether a query was raised", "bool", "0|1"),
        **_behaviour("adj", "behaviour flown after safe adjustment H''"),
        "formation": _c("formation prototype flown", "-", "column|diamond|wedge|ring|line"),
        "formation_wanted": _c(
            "formation prototype the target (prediction or held answer) asked for",
            "-",
            "column|diamond|wedge|ring|line or empty",
        ),
        "override": _c(
            "why what was flown differs from the target: the formation did not fit the free "
            "space at the safety distance, no route at the target height (sentences joined "
            "by '; '); empty when the target was flown"
        ),
        "loss": _c("behaviour-adjustment loss of the chosen prototype", "-", ">=0 or empty"),
        "region_area_m2": _c("area of the obstacle-free convex region", "m^2", ">=0"),
    },
    "queries": {
        "decision_idx": _c("decision point that raised the query", "-", ">=0"),
        "state": _c(
            "query state (withdrawn: open when its mission stopped, a pause among them; "
            "asked again when it continued, not expired)",
            "-",
            "pending|answered|expired|withdrawn",
        ),
        "features": _c(
            "swarm-state features at the query (JSON list; `elements` names its entries "
            "in order, with their units)"
        ),
        "descriptors": _c(
            "place descriptors at the query, the model's inputs (JSON list, standardised "
            "as decisions.descriptors; `elements` names its entries in order)",
            "z-score",
        ),
        **_behaviour("cur", "behaviour flown when asked"),
        **_behaviour("pred", "predicted preference when asked"),
        **_behaviour("var", "epistemic variance when asked", squared=True),
        "asked_at": _c("when the query was raised", _ISO),
        "deadline_at": _c("when the query expires unanswered", _ISO),
        "answered_at": _c("when the query was answered", _ISO),
        "expired_at": _c("when the query expired", _ISO),
    },
    "feedback": {
        "query_id": _c("query answered"),
        "quality": _c("rating of task quality", "Likert", "1-7"),
        "progress": _c("rating of task progress", "Likert", "1-7"),
        "safety": _c("rating of robot safety", "Likert", "1-7"),
        **_behaviour("pref", "preferred behaviour H' given by the participant"),
        "pref_formation_name": _c(
            "formation prototype nearest the preferred formation code (what was picked)",
            "-",
            "column|diamond|wedge|ring|line",
        ),
        "response_time_s": _c("time from the query being raised to the answer", "s", ">=0"),
        "source": _c("where the answer came from", "-", "rest|viewer"),
    },
    "trajectories": {
        "drone": _c("drone index", "-", ">=0"),
        "x_m": _c("drone position east", "m", "site"),
        "y_m": _c("drone position north", "m", "site"),
        "z_m": _c("drone position up", "m", ">=0"),
        "vx_mps": _c("drone velocity east", "m/s", "-"),
        "vy_mps": _c("drone velocity north", "m/s", "-"),
        "vz_mps": _c("drone velocity up", "m/s", "-"),
    },
    "model_versions": {
        "version": _c("model version number within the study", "-", ">=1"),
        "kind": _c("how the version was made", "-", "fit|update|refit"),
        "num_data": _c("feedback rows the model was trained on", "-", ">=0"),
        "condition": _c("study condition whose model this is (empty in rows before v6)"),
        "population_rows": _c(
            "population answers (ended sessions', and a prior study's) the model was fitted "
            "on; empty for update rows and rows before v6",
            "-",
            ">=0 or empty",
        ),
        "metrics": _c("model metrics (JSON)"),
    },
    "assignment_tombstones": {
        "assigned_at": _c("when the withdrawn participant's session was assigned", _ISO),
        "withdrawn_at": _c("when the participant withdrew (their data was deleted)", _ISO),
    },
    "events": {
        "at": _c("when the event happened", _ISO),
        "kind": _c("event kind"),
        "payload": _c("event details (JSON)"),
    },
}


def column_info(table: str, column: str) -> Column | None:
    """The codebook entry of ``table.column``, or None when undocumented."""
    return TABLES.get(table, {}).get(column) or _COMMON.get(column)


def codebook_for(
    columns_by_table: dict[str, list[str]],
    elements: Mapping[str, Sequence[Element]] | None = None,
) -> dict[str, dict[str, Column]]:
    """The codebook restricted to the exported columns.

    Args:
        columns_by_table: the exported columns of each table.
        elements: ``{column: [element, ...]}``, what each entry of a JSON-list column
            (:data:`VECTOR_COLUMNS`) is, in the list's order; listed, numbered, under
            the column's ``elements`` in every table that has the column.

    Raises:
        ValueError: an exported column has no codebook entry.
    """
    out: dict[str, dict[str, Column]] = {}
    for table, columns in columns_by_table.items():
        out[table] = {}
        for column in columns:
            info = column_info(table, column)
            if info is None:
                raise ValueError(f"column {table}.{column} has no codebook entry")
            listed = (elements or {}).get(column)
            if listed is not None:
                info = {
                    **info,
                    "elements": [
                        {
                            "index": i,
                            "name": e["name"],
                            "unit": e["unit"],
                            "meaning": e["meaning"],
                        }
                        for i, e in enumerate(listed)
                    ],
                }
            out[table][column] = info
    return out
