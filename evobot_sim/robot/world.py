"""The EvoBot arena in PyBullet: one DIRECT client, the layout as static bodies, the robot.

Section 4.2 of Karimpanal & Bouffanais: a 1.8 m x 1.8 m arena with white
walls and obstacles, the differential-drive EvoBot with three IR rangers.  Real physics
in ``p.DIRECT`` mode, never a kinematic stand-in.

Scene
    an infinite collision plane at z = 0 (a thin grey box is its visual: TinyRenderer
    draws boxes, not planes), the border walls as four boxes and every obstacle of the
    :class:`arena.layout.Layout` as a box, all static (mass 0) with the layout's colour
    (white when the file gives none) and height (:data:`DEFAULT_HEIGHT_M` when none).
    Only layouts in metres are accepted.
Rates
    explicit :class:`evobot_sim.robot.drive.ControlTiming` (240 Hz physics, 3 Hz control by
    default; the ratio is checked to be an integer there).  Physics profiles
    (:data:`PHYSICS_PROFILES`): ``"default"`` is Bullet's own 50 solver iterations;
    ``"fast"`` uses 10, about 1.8x faster per control step; its trajectory error against
    the default is bounded by ``tests/test_world.py`` (< 15 mm, < 0.05 rad; measured
    over 8 seeds of 20 s random driving on open floor: at most 7.4 mm and 0.025 rad).
Reset by restoring a saved state
    at construction the robot is loaded at a parking pose outside the arena, settles for
    one held control step, and the whole world is saved once with ``saveState``.
    :meth:`World.place_robot` restores that state (``restoreState``: positions,
    velocities, joint states and contact caches, identical whatever happened before),
    teleports the settled robot to the requested pose, re-sends the motor commands
    (``restoreState`` does not restore motor targets; bullet3 #4364) and re-disables
    sleeping.  No body is ever added after construction and ``saveState`` is called
    once (each call keeps its snapshot in memory, bullet3 #3248), so memory stays flat
    over any number of resets.
Start poses
    :meth:`World.random_free_pose` draws uniform poses in the free space, rejecting any
    where the robot's footprint disc comes within ``body_clearance`` of a wall or box,
    or where an IR ray's exact distance is within ``CLOSE_RANGE_M + range_margin`` (so
    the first noisy reading cannot be "close" either).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from arena import geometry
from arena.layout import Box, Circle, Layout, load_layout

from evobot_sim.robot.drive import ControlStepper, ControlTiming, hold, run_control_step
from evobot_sim.errors import InputError
from evobot_sim.robot.gating import CLOSE_RANGE_M
from evobot_sim.robot.body import RobotHandle, load_into
from evobot_sim.robot.model import RobotModel
from evobot_sim.robot.sensors import IRModel, IRSensors

__all__ = ["PHYSICS_PROFILES", "DEFAULT_HEIGHT_M", "World", "resolve_layout"]

#: solver iterations per profile ("default" = Bullet's own value)
PHYSICS_PROFILES = {"default": 50, "fast": 10}
#: wall/obstacle height when the layout gives none (m); taller than the 5 cm IR rays
DEFAULT_HEIGHT_M = 0.10
_WHITE = (1.0, 1.0, 1.0, 1.0)
_FLOOR_RGBA = (0.42, 0.42, 0.45, 1.0)
_PARK = (-1.0, -1.0, 0.0)  # where the robot settles before the state is saved
GRAVITY = 9.81


#: the robot arena's side must lie in this range (m): the EvoBot's is 1.8 m
ARENA_SIZE_RANGE_M = (0.2, 100.0)
#: the free space must hold the robot's footprint disc with this clearance on each side, plus
#: a position farther than the "close" range from the walls (start poses need one)
START_CLEARANCE_M = 0.02


def resolve_layout(layout: str | Layout, goals: Sequence[str] = (), what: str = "target") -> Layout:
    """A :class:`Layout` (name/path loaded) fit for the robot: metres, a square arena of sane size with room for the
    robot, holding every goal of ``goals`` (e.g. a study's targets, its ``what``).

    Refused with :class:`InputError` naming the file: other units, a non-square arena, a
    side outside :data:`ARENA_SIZE_RANGE_M`, free space (inside the border wall) too
    small for the robot's footprint (from the URDF) plus :data:`START_CLEARANCE_M` and
    the "close" range on every side (no start pose could exist), or a goal of ``goals`` it lacks.
    """
    L = layout if isinstance(layout, Layout) else load_layout(layout)
    have = [g.name for g in L.goals]
    missing = [n for n in goals if n not in have]
    if missing:
        raise InputError(f"{L.source}: has no goal {missing[0]!r} (the study's {what}s: {', '.join(goals)}; "
                         f"the layout's goals: {', '.join(have) or 'none'})")
    if L.units != "m":
        raise InputError(f"{L.source}: the robot arena needs units = \"m\", got {L.units!r}")
    if L.width != L.height:
        raise InputError(f"{L.source}: the robot's features need a square arena, "
                         f"got {L.width:g} x {L.height:g} m")
    lo, hi = ARENA_SIZE_RANGE_M
    if not lo <= L.width <= hi:
        raise InputError(f"{L.source}: arena side {L.width:g} m is outside {lo:g}..{hi:g} m")
    need = 2 * (RobotModel.load().footprint_radius + START_CLEARANCE_M + CLOSE_RANGE_M)
    free = float(min(L.free_hi - L.free_lo))
    if free <= need:
        raise InputError(f"{L.source}: free space {free:g} m (inside the walls) is too small for the robot: it "
                         f"needs more than {need:.3g} m (footprint, clearance and the {CLOSE_RANGE_M:g} m close range "
                         f"on each side)")
    return L


class World:
    """A PyBullet DIRECT client holding the arena and one EvoBot.

    Parameters
    ----------
    layout : str or Layout
        Layout name (``"evobot"``) or path, or a loaded layout; must be in metres.
    timing : ControlTiming, optional
        Physics and control rates (default 240 Hz / 3 Hz).
    physics : {"default", "fast"}
        Solver-iteration profile, see :data:`PHYSICS_PROFILES`.
    model : RobotModel, optional
        Robot description (default: the packaged URDF).
    ir_model : IRModel, optional
        IR range model (default: the fitted EvoBot numbers).
    """

    def __init__(self, layout: str | Layout = "evobot", timing: ControlTiming | None = None,
                 physics: str = "default", model: RobotModel | None = None,
                 ir_model: IRModel | None = None):
        import pybullet as p

        if physics not in PHYSICS_PROFILES:
            raise InputError(f"physics profile must be one of {sorted(PHYSICS_PROFILES)}, "
                             f"got {physics!r}")
        self.layout = resolve_layout(layout)
        self.timing = timing or ControlTiming()
        self.physics = physics
        self.solver_iterations = PHYSICS_PROFILES[physics]
        self.model = model or RobotModel.load()
        self._p = p
        self.client_id = p.connect(p.DIRECT)
        try:
            cid = self.client_id
            p.setGravity(0, 0, -GRAVITY, physicsClientId=cid)
            self.timing.apply(cid, self.solver_iterations)
            self.floor_id = self._build_floor()
            self.wall_ids = tuple(self._add_box(b) for b in self._wall_boxes())
            self.obstacle_ids = tuple(self._add_box(b) for b in self.layout.obstacles)
            self.robot: RobotHandle = load_into(cid, _PARK, self.model)
            self.ir = IRSensors(self.robot, ir_model)
            run_control_step(self.robot, self.timing, None)  # settle on the floor
            com = p.getBasePositionAndOrientation(self.robot.body_id, physicsClientId=cid)
            pos0, orn0 = p.multiplyTransforms(*com, *self.robot.inertial_to_link)  # URDF base frame
            yaw0 = p.getEulerFromQuaternion(orn0)[2]
            # the settled tilt with the yaw taken out; place_robot puts the yaw back
            self._tilt = p.multiplyTransforms([0, 0, 0], p.getQuaternionFromEuler([0, 0, -yaw0]),
                                              [0, 0, 0], orn0)[1]
            self._base_z = float(pos0[2])
            self._link_to_inertial = p.invertTransform(*self.robot.inertial_to_link)
            self.state_id = p.saveState(physicsClientId=cid)
            self._stepper = ControlStepper(self.robot, self.timing)
        except BaseException:
            self.close()
            raise
        self.n_bodies = p.getNumBodies(physicsClientId=self.client_id)
        self._fp = self.model.footprint_radius

    # ------------------------------------------------------------------ scene
    def _build_floor(self) -> int:
        p, cid, L = self._p, self.client_id, self.layout
        col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[L.width / 2 + 0.6, L.height / 2 + 0.6, 0.001],
                                  visualFramePosition=[0, 0, -0.001], rgbaColor=_FLOOR_RGBA,
                                  physicsClientId=cid)
        return p.createMultiBody(0, col, vis, basePosition=[L.width / 2, L.height / 2, 0.0],
                                 physicsClientId=cid)

    def _wall_boxes(self) -> list[Box]:
        L, w = self.layout, self.layout.walls
        if not w.border:
            return []
        t, W, H = w.thickness, L.width, L.height
        kw = {"height": w.height, "colour": w.colour}
        return [Box("wall_south", (W / 2, t / 2), (W, t), **kw),
                Box("wall_north", (W / 2, H - t / 2), (W, t), **kw),
                Box("wall_west", (t / 2, H / 2), (t, H - 2 * t), **kw),
                Box("wall_east", (W - t / 2, H / 2), (t, H - 2 * t), **kw)]

    def _add_box(self, b: Box) -> int:
        """A static (mass 0) box body for a wall or an obstacle."""
        p, cid = self._p, self.client_id
        h = b.height if b.height is not None else DEFAULT_HEIGHT_M
        half = [b.size[0] / 2, b.size[1] / 2, h / 2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(b.colour or _WHITE),
                                  physicsClientId=cid)
        return p.createMultiBody(0, col, vis, basePosition=[b.center[0], b.center[1], h / 2],
                                 physicsClientId=cid)

    @property
    def static_ids(self) -> tuple[int, ...]:
        """Body ids of the floor, the walls and the obstacles."""
        return (self.floor_id, *self.wall_ids, *self.obstacle_ids)

    # ------------------------------------------------------------------ robot
    def _teleport(self, pose: Sequence[float]) -> None:
        """Put the settled robot's base frame at ``(x, y, yaw)`` (no physics step)."""
        p, cid = self._p, self.client_id
        x, y, yaw = (float(v) for v in pose)
        orn = p.multiplyTransforms([0, 0, 0], p.getQuaternionFromEuler([0, 0, yaw]),
                                   [0, 0, 0], self._tilt)[1]
        com_pos, com_orn = p.multiplyTransforms([x, y, self._base_z], orn, *self._link_to_inertial)
        p.resetBasePositionAndOrientation(self.robot.body_id, com_pos, com_orn, physicsClientId=cid)
        p.resetBaseVelocity(self.robot.body_id, [0, 0, 0], [0, 0, 0], physicsClientId=cid)

    def place_robot(self, pose: Sequence[float]) -> None:
        """Reset the world to the saved state with the robot at rest at ``(x, y, yaw)``."""
        p, cid = self._p, self.client_id
        p.restoreState(stateId=self.state_id, physicsClientId=cid)
        self._teleport(pose)
        hold(self.robot)  # restoreState keeps no motor targets: send them again
        p.changeDynamics(self.robot.body_id, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
                         physicsClientId=cid)

    def step(self, action: int | None) -> None:
        """One control step: command ``action`` (``None``: hold still) and step the physics.

        :func:`evobot_sim.robot.drive.run_control_step`'s numbers bit for bit, through its precomputed
        :class:`~evobot_sim.robot.drive.ControlStepper` (one ``stepSimulation`` of 80 sub-steps).
        """
        self._stepper(action)

    def footprint_clear(self, xy, clearance: float = 0.0) -> bool:
        """Whether the robot's footprint disc at ``xy`` keeps ``clearance`` from every wall and box."""
        L, r = self.layout, self._fp + clearance
        pt = np.asarray(xy, dtype=float).reshape(1, 2)
        if not geometry.inside_rect(pt, L.free_lo + r, L.free_hi - r)[0]:
            return False
        return not (len(L.obstacles) and
                    geometry.point_box_distance(pt, L.obstacle_lo, L.obstacle_hi).min() < r)

    def random_free_pose(self, rng: np.random.Generator, body_clearance: float = 0.02,
                         range_margin: float = 0.03, avoid: Sequence[Circle] = (),
                         max_tries: int = 10_000) -> np.ndarray:
        """A uniform random pose ``[x, y, yaw]`` that is collision-free and not "close".

        ``avoid``: discs the position must lie outside (e.g. the task's goal).  Leaves
        the robot at the returned pose without restoring the saved state; call
        :meth:`place_robot` with it to start from there.

        Raises
        ------
        InputError
            If no such pose is found in ``max_tries`` draws (an arena without room).
        """
        L = self.layout
        lo, hi = L.free_lo + self._fp + body_clearance, L.free_hi - self._fp - body_clearance
        limit = CLOSE_RANGE_M + range_margin
        for _ in range(max_tries):
            xy = rng.uniform(lo, hi)
            yaw = rng.uniform(-math.pi, math.pi)
            if not self.footprint_clear(xy, body_clearance) or any(
                    math.dist(xy, c.center) <= c.radius for c in avoid):
                continue
            pose = np.array([xy[0], xy[1], yaw])
            self._teleport(pose)
            if self.ir.true_distances().min() > limit:
                return pose
        raise InputError(f"{L.source}: no collision-free start pose farther than {limit:g} m from "
                         f"every obstacle in {max_tries} draws")

    # ------------------------------------------------------------------ bookkeeping
    def num_bodies(self) -> int:
        return self._p.getNumBodies(physicsClientId=self.client_id)

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        cid = getattr(self, "client_id", None)
        if cid is not None and self._p.isConnected(cid):
            self._p.disconnect(cid)
        self.client_id = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

