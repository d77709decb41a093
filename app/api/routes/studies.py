"""Studies (experimenter only): create, list, read, export."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query, Response, status

from app.core.ids import new_id
from app.deps import AdminDep, StateDep
from app.schemas import StudyCreate, StudyPublic
from app.services.export import export_study
from db import records

router = APIRouter(prefix="/api/studies", tags=["studies"])


def study_public(row: dict[str, object]) -> StudyPublic:
    return StudyPublic.model_validate(row, strict=False)


@router.post("", status_code=status.HTTP_201_CREATED)
def create_study(body: StudyCreate, state: StateDep, _: AdminDep) -> StudyPublic:
    """Create a study from its configuration."""
    study_id = new_id("st")
    records.create_study(state.database, study_id, body.name, body.config.model_dump())
    return study_public(records.get_study(state.database, study_id))


@router.get("")
def list_studies(state: StateDep, _: AdminDep) -> list[StudyPublic]:
    """Every study, oldest first."""
    return [study_public(r) for r in records.list_studies(state.database)]


@router.get("/{study_id}")
def get_study(study_id: str, state: StateDep, _: AdminDep) -> StudyPublic:
    return study_public(records.get_study(state.database, study_id))


@router.get(
    "/{study_id}/export",
    response_class=Response,
    responses={200: {"content": {"application/zip": {}}, "description": "zip of every table"}},
)
def export(
    study_id: str,
    state: StateDep,
    _: AdminDep,
    format: Literal["csv", "jsonl"] = Query(default="csv"),
    include_demo: bool = Query(
        default=False,
        description="also export the demo sessions (sessions.demo: the one `python -m app` "
        "makes for the participant link it prints) and their participants' rows",
    ),
) -> Response:
    """Every table of the study as CSV or JSONL, zipped with ``codebook.json`` (which
    names every entry of the ``features`` and ``descriptors`` lists)."""
    payload = export_study(state.database, study_id, format, include_demo=include_demo)
    return Response(
        content=payload,
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="{study_id}-{format}.zip"'},
    )
