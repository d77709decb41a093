"""The pybullet side: a site's bodies, the water plane, velocity-controlled drones, rays.

Each :class:`World` owns one pybullet client in DIRECT mode and passes its
``physicsClientId`` on every call, so any number of worlds live in one process
(one per thread). Drones are spheres of radius :data:`DRONE_RADIUS_M` pushed by
an external force that realises a first-order velocity response with time
constant ``tau_s`` and an acceleration limit ``a_max_mps2`` on top of gravity
compensation; a sphere cannot flip, and contacts come from pybullet.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import pybullet as pb
from numpy.typing import NDArray

from sim.site import Site

log = logging.getLogger(__name__)

DRONE_RADIUS_M: Final = 0.3
DRONE_MASS_KG: Final = 1.5
GRAVITY_MPS2: Final = 9.81
KIND_WATER: Final = "water"
KIND_DRONE: Final = "drone"
DRONE_GROUP: Final = 4
RAY_MASK: Final = 3
"""Collision groups the scan's rays test: the static bodies (1, 2), not the drones (4)."""
SCALAR_MAX_DRONES: Final = 12
"""Up to this many drones the physics substeps run in Python floats, beyond on arrays."""


@dataclass(frozen=True, slots=True)
class DroneDynamics:
    """First-order velocity tracking with an acceleration limit.

    Attributes:
        tau_s: velocity time constant.
        a_max_mps2: acceleration limit (norm).
        physics_hz: physics rate.
    """

    tau_s: float = 0.5
    a_max_mps2: float = 6.0
    physics_hz: float = 60.0

    def acceleration(
        self, v_mps: NDArray[np.float64], v_cmd_mps: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Commanded acceleration ``(n, 3)`` toward ``v_cmd`` from ``v`` (both ``(n, 3)``).

        First order, ``(v_cmd − v) / τ``, split into the part along the current
        velocity (speed change) and the rest (turning). The ``a_max`` budget goes to
        the speed change first, so a drone above its command brakes at
        ``min(a_max, (|v| − |v_cmd|) / τ)`` or harder; the turn gets what remains.
        Either way the next velocity is a convex combination of ``v`` and a point no
        faster than ``v_cmd``, so the speed never exceeds ``max(|v|, |v_cmd|)``.
        """
        dt = 1.0 / self.physics_hz
        a_max = self.a_max_mps2
        err = v_cmd_mps - v_mps
        speed = np.sqrt(np.einsum("ij,ij->i", v_mps, v_mps))
        v_hat = v_mps / np.maximum(speed, 1e-9)[:, None]
        v_hat[speed < 1e-9] = 0.0
        e_par = np.einsum("ij,ij->i", err, v_hat)
        err_perp = err - e_par[:, None] * v_hat
        # no overshoot within one physics step: at most the whole error per step
        gain = min(1.0 / self.tau_s, 1.0 / dt)
        a_par = np.minimum(np.maximum(e_par * gain, -a_max), a_max)
        a_perp = err_perp * gain
        perp_norm = np.sqrt(np.einsum("ij,ij->i", a_perp, a_perp))
        room = np.sqrt(np.maximum(a_max * a_max - a_par * a_par, 0.0))
        shrink = np.minimum(room / np.maximum(perp_norm, 1e-12), 1.0)  # 1 while it fits
        return np.asarray(a_par[:, None] * v_hat + a_perp * shrink[:, None], dtype=np.float64)

    def acceleration_rows(
        self, v_mps: list[list[float]], v_cmd_mps: list[list[float]]
    ) -> list[tuple[float, float, float]]:
        """:meth:`acceleration` one drone at a time in Python floats (rows ``[x, y, z]``),
        the same operations in the same order, so the same numbers; for a few drones
        this is several times faster than the array version, whose cost is per call."""
        dt = 1.0 / self.physics_hz
        a_max = self.a_max_mps2
        gain = min(1.0 / self.tau_s, 1.0 / dt)
        sqrt = math.sqrt
        out = []
        for (vx, vy, vz), (cx, cy, cz) in zip(v_mps, v_cmd_mps, strict=True):
            ex, ey, ez = cx - vx, cy - vy, cz - vz
            speed = sqrt(vx * vx + vy * vy + vz * vz)
            if speed < 1e-9:
                hx = hy = hz = 0.0
            else:
                hx, hy, hz = vx / speed, vy / speed, vz / speed
            e_par = ex * hx + ey * hy + ez * hz
            px, py, pz = (
                (ex - e_par * hx) * gain,
                (ey - e_par * hy) * gain,
                (ez - e_par * hz) * gain,
            )
            a_par = min(max(e_par * gain, -a_max), a_max)
            perp_norm = sqrt(px * px + py * py + pz * pz)
            room = sqrt(max(a_max * a_max - a_par * a_par, 0.0))
            shrink = min(room / max(perp_norm, 1e-12), 1.0)
            out.append(
                (a_par * hx + px * shrink, a_par * hy + py * shrink, a_par * hz + pz * shrink)
            )
        return out

    def braking_envelope(self, speed_mps: float, cap_mps: float, duration_s: float) -> float:
        """Speed bound ``duration_s`` after the cap fell to ``cap_mps`` from a bound of
        ``speed_mps``: braking at ``min(a_max, (s − cap) / τ)``, integrated at the
        physics rate (the slowest a drone above its cap slows down)."""
        s = speed_mps
        dt = 1.0 / self.physics_hz
        for _ in range(max(1, round(duration_s * self.physics_hz))):
            if s <= cap_mps:
                return cap_mps
            s -= min(self.a_max_mps2, (s - cap_mps) / self.tau_s) * dt
        return max(s, cap_mps)


@dataclass(frozen=True, eq=False)
class WorldState:
    """The drones as pybullet holds them (world frame), for
    :meth:`World.export_state` / :meth:`World.restore_state`.

    Attributes:
        positions_m: ``(n, 3)`` base positions.
        orientations_xyzw: ``(n, 4)`` base orientations, quaternions ``x, y, z, w``.
        velocities_mps: ``(n, 3)`` linear velocities.
        angular_rad_s: ``(n, 3)`` angular velocities.
    """

    positions_m: NDArray[np.float64]
    orientations_xyzw: NDArray[np.float64]
    velocities_mps: NDArray[np.float64]
    angular_rad_s: NDArray[np.float64]


class World:
    """One pybullet client holding a site and ``n`` drones."""

    def __init__(
        self,
        site: Site,
        start_positions_m: NDArray[np.float64],
        dynamics: DroneDynamics | None = None,
    ) -> None:
        self.site = site
        self.dynamics = dynamics or DroneDynamics()
        self.client = pb.connect(pb.DIRECT)
        cid = self.client
        pb.setGravity(0.0, 0.0, -GRAVITY_MPS2, physicsClientId=cid)
        pb.setTimeStep(1.0 / self.dynamics.physics_hz, physicsClientId=cid)
        self.kind_of: dict[int, str] = {}
        # One static compound body per (tile, class): Bullet's per-step cost grows with
        # the number of bodies, not with the children of a compound. Static bodies are
        # made in maximal coordinates (plain static rigid bodies): a fixed-base
        # multibody still costs the multibody world a little every step.
        groups: dict[tuple[int, str], list[int]] = {}
        for k, body in enumerate(site.bodies):
            tile = next((i for i, t in enumerate(site.scenes) if t.contains(body.center_m)), -1)
            groups.setdefault((tile, body.kind), []).append(k)
        geom = {"box": pb.GEOM_BOX, "cylinder": pb.GEOM_CYLINDER, "sphere": pb.GEOM_SPHERE}
        for (_, kind), members in sorted(groups.items()):
            bodies = [site.bodies[k] for k in members]
            shape = pb.createCollisionShapeArray(
                shapeTypes=[geom[b.shape] for b in bodies],
                halfExtents=[b.half_extents_m.tolist() for b in bodies],
                radii=[b.radius_m for b in bodies],
                lengths=[b.height_m for b in bodies],
                collisionFramePositions=[b.center_m.tolist() for b in bodies],
                physicsClientId=cid,
            )
            uid = pb.createMultiBody(
                baseMass=0.0,
                baseCollisionShapeIndex=shape,
                basePosition=[0.0, 0.0, 0.0],
                useMaximalCoordinates=True,  # a static rigid body, see below
                physicsClientId=cid,
            )
            self.kind_of[uid] = kind
        half = site.size_m
        water = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=[half, half, 0.25], physicsClientId=cid
        )
        uid = pb.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=water,
            basePosition=[half / 2, half / 2, site.water_level_m - 0.25],
            useMaximalCoordinates=True,
            physicsClientId=cid,
        )
        self.kind_of[uid] = KIND_WATER
        sphere = pb.createCollisionShape(pb.GEOM_SPHERE, radius=DRONE_RADIUS_M, physicsClientId=cid)
        self.drone_ids: list[int] = []
        for p in np.asarray(start_positions_m, dtype=np.float64):
            uid = pb.createMultiBody(
                baseMass=DRONE_MASS_KG,
                baseCollisionShapeIndex=sphere,
                basePosition=p.tolist(),
                physicsClientId=cid,
            )
            pb.changeDynamics(uid, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
            # drones in their own collision group: they still collide with everything,
            # but the environment scan's rays pass through them
            pb.setCollisionFilterGroupMask(uid, -1, DRONE_GROUP, -1, physicsClientId=cid)
            self.drone_ids.append(uid)
            self.kind_of[uid] = KIND_DRONE
        self._drone_set = set(self.drone_ids)
        self._gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
        # the drones' state as read after the last physics step (None: not read yet)
        self._state: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._closed = False
        log.debug("world %d: %d bodies, %d drones", cid, len(self.kind_of), len(self.drone_ids))

    @property
    def n(self) -> int:
        return len(self.drone_ids)

    def state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions ``(n, 3)`` (m) and velocities ``(n, 3)`` (m/s) of the drones."""
        pos, vel = self._read_state()
        return pos.copy(), vel.copy()

    def _read_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The state, read from pybullet once per physics step (nothing else moves the
        drones between steps; :meth:`place` drops it)."""
        if self._state is None:
            cid = self.client
            ids = self.drone_ids
            pos = np.array(
                [pb.getBasePositionAndOrientation(u, physicsClientId=cid)[0] for u in ids],
                dtype=np.float64,
            )
            vel = np.array(
                [pb.getBaseVelocity(u, physicsClientId=cid)[0] for u in ids], dtype=np.float64
            )
            self._state = pos.reshape(-1, 3), vel.reshape(-1, 3)
        return self._state

    def step(self, v_cmd_mps: NDArray[np.float64], duration_s: float) -> int:
        """Track ``v_cmd`` ``(n, 3)`` for ``duration_s`` of physics; returns substeps run.

        The force of each physics step realises :meth:`DroneDynamics.acceleration` from
        the velocity predicted without contacts (Bullet's semi-implicit Euler gives
        ``v + a dt`` exactly unless a contact acted; contacts are picked up when the
        state is read at the next control step). World-frame forces through the centre
        of mass: no torque, and the direction does not depend on how a contact may
        have spun the sphere.
        """
        steps = max(1, round(duration_s * self.dynamics.physics_hz))
        pos, vel = self._read_state()
        self._state = None
        if self.n <= SCALAR_MAX_DRONES:
            self._substeps_scalar(pos.tolist(), vel.tolist(), v_cmd_mps.tolist(), steps)
        else:
            self._substeps_arrays(pos, vel, v_cmd_mps, steps)
        return steps

    def _substeps_arrays(
        self,
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        v_cmd_mps: NDArray[np.float64],
        steps: int,
    ) -> None:
        cid = self.client
        dt = 1.0 / self.dynamics.physics_hz
        for _ in range(steps):
            acc = self.dynamics.acceleration(vel, v_cmd_mps)
            force = DRONE_MASS_KG * (acc + self._gravity)
            for uid, f, x in zip(self.drone_ids, force.tolist(), pos.tolist(), strict=True):
                pb.applyExternalForce(uid, -1, f, x, pb.WORLD_FRAME, physicsClientId=cid)
            pb.stepSimulation(physicsClientId=cid)
            vel = vel + acc * dt
            pos = pos + vel * dt

    def _substeps_scalar(
        self,
        pos: list[list[float]],
        vel: list[list[float]],
        v_cmd_mps: list[list[float]],
        steps: int,
    ) -> None:
        """:meth:`_substeps_arrays` in Python floats (the same numbers; for few drones)."""
        cid = self.client
        dt = 1.0 / self.dynamics.physics_hz
        m, g = DRONE_MASS_KG, GRAVITY_MPS2
        apply, frame = pb.applyExternalForce, pb.WORLD_FRAME
        for _ in range(steps):
            acc = self.dynamics.acceleration_rows(vel, v_cmd_mps)
            next_vel, next_pos = [], []
            for uid, (ax, ay, az), x, (vx, vy, vz) in zip(
                self.drone_ids, acc, pos, vel, strict=True
            ):
                apply(uid, -1, [m * ax, m * ay, m * (az + g)], x, frame, physicsClientId=cid)
                vx, vy, vz = vx + ax * dt, vy + ay * dt, vz + az * dt
                next_vel.append([vx, vy, vz])
                next_pos.append([x[0] + vx * dt, x[1] + vy * dt, x[2] + vz * dt])
            pb.stepSimulation(physicsClientId=cid)
            vel, pos = next_vel, next_pos

    def contacts(self) -> set[tuple[int, int]]:
        """Current contact pairs ``(drone uid, other uid)`` involving a drone."""
        pairs: set[tuple[int, int]] = set()
        for c in pb.getContactPoints(physicsClientId=self.client):
            a, b = int(c[1]), int(c[2])
            if a in self._drone_set:
                pairs.add((a, b))
            elif b in self._drone_set:
                pairs.add((b, a))
        return pairs

    def cast_rays(
        self, from_m: NDArray[np.float64], to_m: NDArray[np.float64]
    ) -> tuple[list[str], NDArray[np.float64]]:
        """Cast rays ``(r, 3) → (r, 3)``; the class hit by each (``""`` for none; rays pass
        through drones) and the hit fraction along the ray ``(r,)`` (1 for none)."""
        results = pb.rayTestBatch(
            from_m.tolist(),
            to_m.tolist(),
            collisionFilterMask=RAY_MASK,
            physicsClientId=self.client,
        )
        kinds: list[str] = []
        frac = np.ones(len(results))
        for i, res in enumerate(results):
            kind = self.kind_of.get(int(res[0]), "")
            if kind == KIND_DRONE:
                kind = ""
            if kind:
                frac[i] = float(res[2])
            kinds.append(kind)
        return kinds, frac

    def place(self, positions_m: NDArray[np.float64], velocities_mps: NDArray[np.float64]) -> None:
        """Teleport the drones to ``positions_m`` ``(n, 3)`` with ``velocities_mps`` ``(n, 3)``."""
        cid = self.client
        self._state = None
        for uid, p, v in zip(
            self.drone_ids, positions_m.tolist(), velocities_mps.tolist(), strict=True
        ):
            pb.resetBasePositionAndOrientation(uid, p, [0.0, 0.0, 0.0, 1.0], physicsClientId=cid)
            pb.resetBaseVelocity(uid, v, [0.0, 0.0, 0.0], physicsClientId=cid)

    def export_state(self) -> WorldState:
        """The drones' poses and velocities as pybullet holds them."""
        cid = self.client
        poses = [pb.getBasePositionAndOrientation(u, physicsClientId=cid) for u in self.drone_ids]
        speeds = [pb.getBaseVelocity(u, physicsClientId=cid) for u in self.drone_ids]
        return WorldState(
            positions_m=np.array([p for p, _ in poses], dtype=np.float64).reshape(-1, 3),
            orientations_xyzw=np.array([q for _, q in poses], dtype=np.float64).reshape(-1, 4),
            velocities_mps=np.array([v for v, _ in speeds], dtype=np.float64).reshape(-1, 3),
            angular_rad_s=np.array([w for _, w in speeds], dtype=np.float64).reshape(-1, 3),
        )

    def restore_state(self, state: WorldState) -> None:
        """Put the drones back into an exported state (the same number of drones).

        Raises:
            ValueError: the state is of another number of drones.
        """
        n = self.n
        shapes = {
            "positions_m": (n, 3),
            "orientations_xyzw": (n, 4),
            "velocities_mps": (n, 3),
            "angular_rad_s": (n, 3),
        }
        for name, shape in shapes.items():
            if np.shape(getattr(state, name)) != shape:
                raise ValueError(f"world state {name} must have shape {shape}")
        cid = self.client
        self._state = None
        for k, uid in enumerate(self.drone_ids):
            pb.resetBasePositionAndOrientation(
                uid,
                state.positions_m[k].tolist(),
                state.orientations_xyzw[k].tolist(),
                physicsClientId=cid,
            )
            pb.resetBaseVelocity(
                uid,
                state.velocities_mps[k].tolist(),
                state.angular_rad_s[k].tolist(),
                physicsClientId=cid,
            )

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            pb.disconnect(physicsClientId=self.client)
