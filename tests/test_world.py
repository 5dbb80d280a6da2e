"""evobot_sim/robot/world.py and arena/evobot*.toml: the PyBullet arena, resets, start poses, profiles."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from arena import geometry
from arena.layout import LayoutError, load_layout
from evobot_sim.robot.drive import ControlTiming
from evobot_sim.errors import InputError
from evobot_sim.robot.gating import CLOSE_RANGE_M
from evobot_sim.robot.world import PHYSICS_PROFILES, World


ARENA_TEXT = (Path(__file__).resolve().parents[1] / "arena" / "evobot.toml").read_text()
OPEN_FLOOR = """units = "m"
[size]
width = 4.0
height = 4.0
[walls]
border = false
"""


@pytest.fixture(scope="module")
def world():
    w = World("evobot")
    yield w
    w.close()


def _rss_kb() -> int:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:"))


# ---------------------------------------------------------------------------- arena files
@pytest.mark.parametrize("name", ["evobot", "evobot_open"])
def test_arena_files_follow_section_4_2(name, model):
    L = load_layout(name)
    assert (L.width, L.height, L.units) == (1.8, 1.8, "m")
    ray_z = model.base_height + model.sensor_poses[:, 2].max()
    assert L.walls.colour == (1.0, 1.0, 1.0, 1.0) and L.walls.height > ray_z + 0.02
    assert all(b.colour == (1.0, 1.0, 1.0, 1.0) and b.height > ray_z + 0.02 for b in L.obstacles)
    assert L.stimulus_names == ("S1", "S2", "S3") and L.task_names == ("S1", "S2", "S3")
    assert [g.name for g in L.goals] == ["S1", "S2", "S3", "T1", "T2", "T3"]
    assert all(g.radius == 0.10 for g in L.goals)  # "within 10 cm"
    S = {s.name: np.array(s.center) for s in L.stimuli}
    for g in L.goals:
        c = np.array(g.center)
        if g.name.startswith("S"):
            np.testing.assert_array_equal(c, S[g.name])  # the goal of task Si is at Si
        else:  # each T physically close to at least one S
            assert min(np.linalg.norm(c - s) for s in S.values()) <= 0.5
        # room to stand in every goal without a sensor reading "close"
        wall = min((c - L.free_lo).min(), (L.free_hi - c).min())
        box = geometry.point_box_distance(c[None], L.obstacle_lo, L.obstacle_hi).min() if L.obstacles else 9
        assert min(wall, box) >= CLOSE_RANGE_M + 0.03 - 1e-9, g.name
    assert len(load_layout("evobot_open").obstacles) < len(load_layout("evobot").obstacles)


def test_layouts_the_robot_cannot_use_are_refused(tmp_path):
    with pytest.raises(InputError, match='units = "m"'):
        World("paper2d")
    # a goal inside an obstacle: refused on load, in one line naming the file
    f = tmp_path / "bad.toml"
    f.write_text(ARENA_TEXT.replace("center = [0.70, 0.45]", "center = [0.95, 0.85]"))
    with pytest.raises(LayoutError) as e:
        World(f)
    assert str(e.value) == f"{f}: obstacle 'pillar' overlaps goal 'T1'"


# ---------------------------------------------------------------------------- the scene
def test_scene_is_static_white_boxes_and_explicit_rates(world):
    cid = world.client_id
    assert world.num_bodies() == 1 + 4 + 3 + 1  # floor, walls, obstacles, robot
    for b in world.static_ids:
        assert p.getDynamicsInfo(b, -1, physicsClientId=cid)[0] == 0.0  # mass 0
    for b in (*world.wall_ids, *world.obstacle_ids):
        assert p.getVisualShapeData(b, physicsClientId=cid)[0][7] == (1.0, 1.0, 1.0, 1.0)
    params = p.getPhysicsEngineParameters(physicsClientId=cid)
    assert params["fixedTimeStep"] == pytest.approx(1 / 240)
    assert params["numSolverIterations"] == PHYSICS_PROFILES["default"] == 50
    assert world.timing.steps_per_control == 80
    with pytest.raises(InputError, match="integer multiple"):
        World("evobot", ControlTiming(240, 7))
    with pytest.raises(InputError, match="physics profile"):
        World("evobot", physics="turbo")


def test_ir_rays_read_the_walls_at_known_distances(world):
    # facing west at x = 0.40: the centre sensor looks at the west wall's face (x = 0.02)
    world.place_robot((0.40, 0.60, math.pi))
    starts, dirs = world.ir.rays_world()
    d = world.ir.true_distances()
    assert d[1] == pytest.approx(starts[1, 0] - 0.02, abs=1e-4)
    # the side sensors at +-72 deg reach the south wall (y = 0.02) / the partition (y = 1.03)
    assert d[0] == pytest.approx((starts[0, 1] - 0.02) / -dirs[0, 1], abs=1e-4)
    assert d[2] == pytest.approx((1.03 - starts[2, 1]) / dirs[2, 1], abs=1e-4)


# ---------------------------------------------------------------------------- resets
def test_place_robot_is_exact_and_history_independent(world):
    acts = [0, 1, 3, 0, None, 2, 4, 0, 0, 1, 2, 0]

    def run(w, pose):
        w.place_robot(pose)
        np.testing.assert_allclose(w.robot.pose2d(), pose, rtol=0, atol=1e-6)
        out = []
        for a in acts:
            w.step(a)
            out.append(w.robot.pose2d())
        return np.array(out)

    pose = np.array([0.9, 0.45, 0.3])
    a = run(world, pose)
    run(world, np.array([1.2, 1.25, 2.0]))  # something else in between
    b = run(world, pose)
    with World("evobot") as fresh:
        c = run(fresh, pose)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    assert np.hypot(*(a[-1, :2] - pose[:2])) > 0.1  # it did drive


def test_memory_stays_flat_over_a_thousand_resets(world):
    rng = np.random.default_rng(0)
    cid, n_bodies, state = world.client_id, world.num_bodies(), world.state_id
    for _ in range(50):  # warm-up
        world.place_robot(world.random_free_pose(rng))
    rss = _rss_kb()
    for i in range(1000):
        world.place_robot(world.random_free_pose(rng))
        if i % 100 == 0:
            world.step(0)
    assert world.num_bodies() == n_bodies and world.state_id == state
    probe = p.saveState(physicsClientId=cid)  # no state was allocated meanwhile
    assert probe == state + 1
    p.removeState(probe, physicsClientId=cid)
    assert _rss_kb() - rss < 4096  # kB


def test_random_start_poses_are_collision_free_and_not_close(world):
    rng = np.random.default_rng(1)
    cid = world.client_id
    for _ in range(40):
        pose = world.random_free_pose(rng)
        world.place_robot(pose)
        assert world.footprint_clear(pose[:2])
        assert world.ir.true_distances().min() > CLOSE_RANGE_M + 0.03
        for b in (*world.wall_ids, *world.obstacle_ids):
            assert not p.getClosestPoints(world.robot.body_id, b, 0.0, physicsClientId=cid)
    a = world.random_free_pose(np.random.default_rng(5))
    np.testing.assert_array_equal(a, world.random_free_pose(np.random.default_rng(5)))


# ---------------------------------------------------------------------------- profiles
def test_fast_profile_stays_close_to_the_default(tmp_path):
    """The 10-iteration profile: bounded trajectory error over 20 s of random driving."""
    worst_xy = worst_yaw = 0.0
    floor = tmp_path / "floor.toml"
    floor.write_text(OPEN_FLOOR)  # nothing to bump into: the error is the solver's alone
    with World(floor) as ref, World(floor, physics="fast") as fast:
        assert p.getPhysicsEngineParameters(physicsClientId=fast.client_id)["numSolverIterations"] == 10
        for seed in range(3):
            acts = np.random.default_rng(seed).integers(0, 5, 60)  # 20 s at 3 Hz
            trajs = []
            for w in (ref, fast):
                w.place_robot((2.0, 2.0, 0.0))
                trajs.append(np.array([(w.step(int(a)), w.robot.pose2d())[1] for a in acts]))
            err = trajs[1] - trajs[0]
            worst_xy = max(worst_xy, np.hypot(err[:, 0], err[:, 1]).max())
            worst_yaw = max(worst_yaw, np.abs(np.angle(np.exp(1j * err[:, 2]))).max())
    assert worst_xy < 0.015 and worst_yaw < 0.05, (worst_xy, worst_yaw)
