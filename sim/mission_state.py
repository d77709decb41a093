"""A mission's whole state at a decision point, to continue it after a restart.

:meth:`sim.mission.Mission.export_state` returns a :class:`MissionState` right
after a decision (and before the control steps that follow it);
:meth:`sim.mission.Mission.restore` puts a freshly built mission of the same
configuration into that state, so that it continues exactly where the exported
one stood: the same simulated time, drones (pybullet poses and velocities), route
progress, behaviour flown, held answer and scene segment, coverage (with its random
generator) and safety counters. What can be rebuilt from the configuration (the
site, obstacles, descriptors, grids, compiled formation programs) is not stored.

:meth:`MissionState.to_bytes` encodes the state as compact JSON (arrays as base64 of
their raw bytes, floats exactly), a few kilobytes for five drones; the same state
always gives the same bytes.
"""

from __future__ import annotations

import base64
import dataclasses
import json
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from sim.behaviour import Behaviour
from sim.coverage import CoverageState
from sim.decision import Adjustment
from sim.navigator import NavigatorState
from sim.records import MissionConfig
from sim.regions import ConvexRegion
from sim.segments import SegmentState
from sim.swarm_state import MonitorState, Pair
from sim.world import WorldState

STATE_VERSION: Final = 2
"""Bumped whenever the encoded state changes; an older state is refused (2: segments with
hysteresis, answers held for a minimum time, the time of the last answer)."""


@dataclass(frozen=True, eq=False)
class MissionState:
    """Everything a :class:`sim.mission.Mission` needs to continue (see the module
    docstring). Times are simulated seconds; positions world metres.

    Attributes:
        config: the configuration of the mission it came from (a restore checks it).
        time_s: simulated time.
        steps: control steps run.
        next_decision_s: when the next decision is due.
        decisions: decisions made.
        last_change_s: when the flown behaviour or formation last changed.
        segment: the scene segment and a new scene type waiting to start one
            (:mod:`sim.segments`).
        held: the answer held for the rest of its segment (and its minimum time), if any.
        held_since_s: when it was given; ``held_segment`` the segment it was given in.
        last_answer_s: when the last question was answered or expired (``None``: none).
        behaviour: H'' flown.
        adjustment: the last behaviour adjustment (``None`` before the first decision).
        region: the last free convex region, if any.
        perm: ``(n,)`` drone-to-slot assignment.
        heading_rad: the formation's heading.
        window_center_m, window_radius_m: the obstacle window of the last decision.
        candidates_at_m, candidates_radius_m: drone positions ``(n, 3)`` and radius of
            the last refresh of the obstacle candidates.
        contacts: contact pairs after the last physics step.
        slots_m: ``(n, 3)`` formation slots.
        finished: the mission has ended.
        world, navigator, coverage, monitor: the parts' own states.
    """

    config: MissionConfig
    time_s: float
    steps: int
    next_decision_s: float
    decisions: int
    last_change_s: float
    segment: SegmentState
    held: Behaviour | None
    held_since_s: float | None
    held_segment: int
    last_answer_s: float | None
    behaviour: Behaviour
    adjustment: Adjustment | None
    region: ConvexRegion | None
    perm: NDArray[np.int64]
    heading_rad: float
    window_center_m: NDArray[np.float64]
    window_radius_m: float
    candidates_at_m: NDArray[np.float64]
    candidates_radius_m: float
    contacts: tuple[Pair, ...]
    slots_m: NDArray[np.float64]
    finished: bool
    world: WorldState
    navigator: NavigatorState
    coverage: CoverageState
    monitor: MonitorState

    def to_bytes(self) -> bytes:
        """The state as UTF-8 JSON (deterministic: the same state, the same bytes)."""
        payload = {"version": STATE_VERSION, "state": _encode(self)}
        return json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()

    @classmethod
    def from_bytes(cls, data: bytes) -> MissionState:
        """Decode :meth:`to_bytes`' output.

        Raises:
            ValueError: not a mission state, or one of another :data:`STATE_VERSION`.
        """
        try:
            payload = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"data is not a mission state: {exc}") from exc
        if not isinstance(payload, dict) or payload.get("version") != STATE_VERSION:
            version = payload.get("version") if isinstance(payload, dict) else None
            raise ValueError(f"data is a mission state of version {version!r}, not {STATE_VERSION}")
        try:
            state = _decode(payload["state"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"data is not a mission state: {exc!r}") from exc
        if not isinstance(state, cls):
            raise ValueError(f"data holds a {type(state).__name__}, not a mission state")
        return state


_TYPES: Final[dict[str, type]] = {
    t.__name__: t
    for t in (
        MissionState,
        WorldState,
        NavigatorState,
        CoverageState,
        MonitorState,
        MissionConfig,
        Behaviour,
        Adjustment,
        ConvexRegion,
        SegmentState,
    )
}


def _encode(value: Any) -> Any:
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, np.ndarray) and value.dtype == np.bool_:
        packed = np.packbits(value.ravel())  # the coverage grid: 8 cells a byte
        return {"$bits": [list(value.shape), base64.b64encode(packed.tobytes()).decode()]}
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        return {
            "$array": [arr.dtype.str, list(arr.shape), base64.b64encode(arr.tobytes()).decode()]
        }
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return {"$tuple": [_encode(v) for v in value]}
    if isinstance(value, list):
        return [_encode(v) for v in value]
    if isinstance(value, dict):
        return {"$dict": {str(k): _encode(v) for k, v in value.items()}}
    name = type(value).__name__
    if _TYPES.get(name) is type(value) and dataclasses.is_dataclass(value):
        fields = {f.name: _encode(getattr(value, f.name)) for f in dataclasses.fields(value)}
        return {"$type": name, "fields": fields}
    raise TypeError(f"cannot encode a {name} in a mission state")


def _decode(value: Any) -> Any:
    if isinstance(value, list):
        return [_decode(v) for v in value]
    if not isinstance(value, dict):
        return value
    if "$array" in value:
        dtype, shape, data = value["$array"]
        flat = np.frombuffer(base64.b64decode(data), dtype=np.dtype(dtype))
        return flat.reshape(shape).copy()
    if "$bits" in value:
        shape, data = value["$bits"]
        bits = np.unpackbits(np.frombuffer(base64.b64decode(data), dtype=np.uint8))
        return bits[: int(np.prod(shape))].astype(bool).reshape(shape)
    if "$tuple" in value:
        return tuple(_decode(v) for v in value["$tuple"])
    if "$dict" in value:
        return {k: _decode(v) for k, v in value["$dict"].items()}
    cls = _TYPES[value["$type"]]
    return cls(**{k: _decode(v) for k, v in value["fields"].items()})
