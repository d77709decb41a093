"""The query threshold calibrated by ``python -m app.closed_loop --calibrate``.

The calibration writes ``calibration.json`` beside this module: the threshold
that gave simulated participants the target number of questions per session in
the ``plba`` condition, with how it was measured. Studies use it as the default
``query_threshold``.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

CALIBRATION_PATH = Path(__file__).with_name("calibration.json")
FALLBACK_THRESHOLD = 0.5
"""Used only when no calibration file exists (a checkout that deleted it)."""


@cache
def calibration() -> dict[str, Any]:
    """The stored calibration record (empty when there is none)."""
    if not CALIBRATION_PATH.exists():
        return {}
    data: dict[str, Any] = json.loads(CALIBRATION_PATH.read_text(encoding="utf-8"))
    return data


def calibrated_threshold() -> float:
    """The calibrated query threshold."""
    return float(calibration().get("threshold", FALLBACK_THRESHOLD))


def write_calibration(record: dict[str, Any]) -> None:
    """Store a calibration record (``threshold`` plus how it was measured)."""
    CALIBRATION_PATH.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n", "utf-8")
    calibration.cache_clear()
