"""Safe-action gating: the table for all 8 sensor combinations; unsafe actions hold still."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pybullet as p
import pytest
from hypothesis import given
from hypothesis import strategies as st

from evobot_sim.robot.drive import Action, ControlTiming, run_control_step
from evobot_sim.robot.gating import CLOSE_RANGE_M, SAFE_ACTIONS, gate, is_close, safe_mask
from evobot_sim.robot.sensors import MAX_RANGE_M, IRSensors

S, CL, CR, SL, SR = (Action.STRAIGHT, Action.CURVE_LEFT, Action.CURVE_RIGHT,
                     Action.SPIN_LEFT, Action.SPIN_RIGHT)
# Written out independently of the module's table: (L, C, R close) -> safe actions
EXPECTED = {
    (0, 0, 0): {S, CL, CR, SL, SR},
    (1, 0, 0): {CR, SR},
    (0, 0, 1): {CL, SL},
    (0, 1, 0): {SL, SR},
    (1, 1, 0): {SR},
    (0, 1, 1): {SL},
    (1, 0, 1): {S, SL, SR},
    (1, 1, 1): {SL, SR},
}
TIMING = ControlTiming()


@pytest.mark.parametrize("combo", sorted(EXPECTED))
def test_table_for_every_combination(combo):
    ranges = [0.25 if c else 0.55 for c in combo]
    mask = safe_mask(ranges)
    assert mask.dtype == bool and mask.shape == (5,)
    assert {Action(i) for i in np.flatnonzero(mask)} == EXPECTED[combo]
    assert mask.any()
    assert is_close(ranges) == any(combo)
    for a in Action:
        assert gate(a, ranges) == (int(a) if a in EXPECTED[combo] else None)


def test_table_is_complete_and_never_empty():
    assert set(SAFE_ACTIONS) == set(itertools.product([False, True], repeat=3))
    assert all(SAFE_ACTIONS.values())


def test_threshold_is_inclusive_and_nothing_is_far():
    assert CLOSE_RANGE_M == 0.30
    assert is_close([0.30, 0.6, 0.6]) and not is_close([0.3001, 0.6, 0.6])
    assert not is_close([MAX_RANGE_M] * 3)
    with pytest.raises(ValueError):
        safe_mask([np.nan, 0.5, 0.5])


@given(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3))
def test_safe_actions_never_steer_towards_a_close_side(ranges):
    mask = safe_mask(ranges)
    left, center, right = (r <= CLOSE_RANGE_M for r in ranges)
    assert mask.any()
    if not (left or center or right):
        assert mask.all()
    if center:  # anything that advances heads at the obstacle
        assert not mask[[S, CL, CR]].any()
    if left and not right:
        assert not mask[[CL, SL]].any()
    if right and not left:
        assert not mask[[CR, SR]].any()


@pytest.fixture
def robot(make_robot):
    """A settled robot on a plane and its IR sensors (tests/conftest.py)."""
    h = make_robot((0.0, 0.0, 0.0), TIMING)
    return h, IRSensors(h)


def _wall(cid, center, yaw):
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.01, 0.5, 0.15], physicsClientId=cid)
    return p.createMultiBody(0, col, basePosition=center,
                             baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]),
                             physicsClientId=cid)


def _gated_step(h, ir, action, rng):
    """The caller's side of the gating: an unsafe action holds the robot (zero speeds)."""
    ranges = ir.read(rng).ranges
    run_control_step(h, TIMING, gate(action, ranges))  # None -> hold for this step
    return ranges


@pytest.mark.parametrize("case", ["front", "left"])
def test_unsafe_actions_do_not_move_the_robot(robot, case):
    h, ir = robot
    rng = np.random.default_rng(5)
    sensor_x, sensor_y = h.model.sensor_poses[1, 0], h.model.sensor_poses[0, 1]
    if case == "front":  # centre sensor 0.20 m from a wall ahead
        _wall(h.client_id, [sensor_x + 0.20 + 0.01, 0, 0.1], 0.0)
        combo, safe = (False, True, False), {SL, SR}
    else:  # left sensor's beam meets a wall parallel to the robot at 0.20 m
        _wall(h.client_id, [0, sensor_y + 0.20 * math.sin(math.radians(72)) + 0.01, 0.1],
              math.pi / 2)
        combo, safe = (True, False, False), {CR, SR}
    ranges = ir.read(rng).ranges
    assert tuple(r <= CLOSE_RANGE_M for r in ranges) == combo
    for action in sorted(set(Action) - safe):
        before = h.pose2d()
        _gated_step(h, ir, action, rng)
        assert np.abs(h.pose2d() - before).max() < 5e-4, Action(action).name
    assert is_close(ir.read(rng).ranges)  # still in the -100 state
    # a safe action moves the robot and turns it away from the obstacle
    before = h.pose2d()
    action = SR if case == "left" else SL
    for _ in range(2):
        _gated_step(h, ir, action, rng)
    turned = h.pose2d()[2] - before[2]
    assert abs(turned) > 0.5 and (turned < 0) == (action == SR)
    # the sensor that saw the obstacle no longer does (it may now be on another side)
    detecting = combo.index(True)
    assert ir.read(rng).ranges[detecting] > CLOSE_RANGE_M
