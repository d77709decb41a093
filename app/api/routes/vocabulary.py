"""What the console calls things and which values it accepts (:mod:`app.vocabulary`)."""

from __future__ import annotations

from fastapi import APIRouter

from app.vocabulary import Vocabulary, vocabulary

router = APIRouter(tags=["vocabulary"])


@router.get("/api/vocabulary")
def get_vocabulary() -> Vocabulary:
    """The behaviours (names, labels, units, ranges, slider steps, starting values), the
    formation prototypes and their codes, the rating scale, the scene types, and the
    bounds of the study and pilot forms. Needs no token: the pages build their forms
    from it before anyone has logged in."""
    return vocabulary()
