"""The four-room world of Barreto et al. (NIPS 2017, Section 5): layout file, dynamics, φ·w = r, gymnasium env."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import evobot_sim  # noqa: F401  (registers the envs)
from arena.grid_layout import load_grid, loads_grid
from arena.layout import LayoutError
from evobot_sim.fourroom.features import StateFeatures, draw_tasks, rewards
from evobot_sim.fourroom.world import DOWN, LEFT, RIGHT, UP, FourRoomWorld


@pytest.fixture(scope="module")
def world():
    return FourRoomWorld(load_grid("fourroom"))


def cell(world, r, c):
    return np.array([world.index[r, c]])


def test_layout_is_the_reference_four_rooms():
    g = load_grid("fourroom")
    assert g.shape == (13, 13) and g.starts == ((12, 0),) and g.goal == (0, 12)
    assert g.n_objects == 12 and g.n_classes == 3
    assert [sum(k == c for _, _, k in g.objects) for c in range(3)] == [4, 4, 4]
    # the cross of walls: column 6 and row 6 are walls except the doorways
    assert (~g.walls[:, 6]).nonzero()[0].tolist() == [2, 3, 9, 10]
    assert (~g.walls[6, :]).nonzero()[0].tolist() == [2, 3, 9, 10]


@pytest.mark.parametrize("text, problem", [
    ("", "no grid rows"),
    ("S.G1\nS.G", "row 1 (line 2) has 3 cells, row 0 has 4"),
    ("S.G1\n..Z.", "unknown cell 'Z'"),
    ("..G1", "no start cell"),
    ("S.G1G", "exactly one goal"),
    ("S..G", "no objects"),
    ("S.G2", "numbered 1..K without gaps"),
    ("SXG1", "goal cell at row 0, column 2 cannot be reached"),
])
def test_bad_grid_is_one_line_naming_the_file(text, problem):
    with pytest.raises(LayoutError) as e:
        loads_grid(text, "arena/bad.grid")
    msg = str(e.value)
    assert msg.startswith("arena/bad.grid: ") and problem in msg and "\n" not in msg


def test_unknown_packaged_grid_names_the_choices():
    with pytest.raises(LayoutError, match="fourroom"):
        load_grid("no_such_world")


def test_walls_and_grid_edge_block_moves(world):
    c0 = cell(world, 12, 0)  # the start, bottom-left corner
    for a in (LEFT, DOWN):
        nxt, col, phi, term = world.step(c0, np.zeros(1, np.int64), np.array([a]))
        assert nxt[0] == c0[0] and not phi.any() and not term[0]
    c = cell(world, 12, 5)  # right of it is the wall column 6
    assert world.step(c, np.zeros(1, np.int64), np.array([RIGHT]))[0][0] == c[0]
    nxt = world.step(cell(world, 3, 5), np.zeros(1, np.int64), np.array([RIGHT]))[0]
    assert nxt[0] == world.index[3, 6]  # a doorway cell
    assert world.step(cell(world, 5, 3), np.zeros(1, np.int64), np.array([DOWN]))[0][0] == world.index[6, 3]


def test_object_collected_once_per_episode(world):
    start = cell(world, 1, 0)  # object of class 1 at (0, 0) above it
    nxt, col, phi, _ = world.step(start, np.zeros(1, np.int64), np.array([UP]))
    assert phi[0].tolist() == [1, 0, 0, 0] and col[0] == 1
    back, col2, phi2, _ = world.step(nxt, col, np.array([DOWN]))
    again, col3, phi3, _ = world.step(back, col2, np.array([UP]))
    assert not phi2.any() and not phi3.any() and col3[0] == 1
    # bumping the wall on the object cell does not collect it a second time
    assert not world.step(again, col3, np.array([UP]))[2].any()
    # a fresh episode (nothing collected) collects it again
    assert world.step(start, np.zeros(1, np.int64), np.array([UP]))[2][0, 0] == 1


def test_goal_is_terminal_and_pays_its_feature(world):
    nxt, _, phi, term = world.step(cell(world, 1, 12), np.zeros(1, np.int64), np.array([UP]))
    assert nxt[0] == world.goal and term[0] and phi[0].tolist() == [0, 0, 0, 1]


def test_phi_dot_w_is_the_reward_on_random_walks(world):
    """φ(s, a, s′)·w equals the reward of every transition, computed independently from the grid."""
    rng = np.random.default_rng(3)
    w = draw_tasks(rng, 1, 3)[0]
    assert w[-1] == 1 and (np.abs(w[:3]) <= 1).all()
    g = world.layout
    obj = {(r, c): (i, k) for i, (r, c, k) in enumerate(g.objects)}
    B = 64
    c, col = np.full(B, world.starts[0]), np.zeros(B, np.int64)
    taken = [set() for _ in range(B)]
    for _ in range(300):
        a = rng.integers(4, size=B)
        c2, col, phi, term = world.step(c, col, a)
        r = rewards(phi, w)
        for b in range(B):
            rc = tuple(world.cell_rc[c2[b]])
            expect = 0.0
            if c2[b] != c[b] and rc == g.goal:
                expect = 1.0
            elif c2[b] != c[b] and rc in obj and obj[rc][0] not in taken[b]:
                taken[b].add(obj[rc][0])
                expect = w[obj[rc][1]]
            assert r[b] == expect
        c = np.where(term, world.starts[0], c2)
        col = np.where(term, 0, col)
        for b in np.flatnonzero(term):
            taken[b] = set()


def test_state_features_unit_norm_and_track_remaining_objects(world):
    f = StateFeatures(world)
    x = f(np.array([world.index[3, 3], world.index[3, 3]]), np.array([0, 0b101]))
    assert np.allclose((x ** 2).sum(axis=1), 1.0)
    assert (x[0] > 0).sum() == 13 and (x[1] > 0).sum() == 11
    assert x[1, world.n_cells + world.index[3, 3] * 12 + 0] == 0 and x[0, world.n_cells + world.index[3, 3] * 12] > 0


def test_gymnasium_env_passes_check_env_and_renders():
    env = gymnasium.make("evobot_sim/FourRoom-v0", render_mode="rgb_array")
    assert env.spec.max_episode_steps == 200
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=0)
    assert obs["cell"] == env.unwrapped.world.starts[0] and not obs["collected"].any()
    img = env.render()
    assert img.shape == (13 * 16, 13 * 16, 3) and img.dtype == np.uint8
    assert (img[12 * 16 + 8, 0 * 16 + 8] == 0).all()  # the agent at the start cell
    assert (img[0 * 16 + 1, 12 * 16 + 1] == (30, 180, 60)).all()  # the goal


def test_gymnasium_env_reward_is_phi_dot_w_and_truncates_at_200():
    w = np.array([0.5, -0.25, 1.0, 1.0])
    env = gymnasium.make("evobot_sim/FourRoom-v0", w=w)
    env.reset(seed=1)
    steps, trunc = 0, False
    rng = np.random.default_rng(0)
    while not trunc:
        _, r, term, trunc, info = env.step(int(rng.integers(4)))
        assert r == pytest.approx(info["phi"] @ w, abs=0) and (info["w"] == w).all()
        steps += 1
        if term:
            break
    assert steps <= 200 and (term or steps == 200)
