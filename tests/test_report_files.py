"""A report's files as values written at once: the file kinds, the checks' reach from their results, the replay."""

import json

import numpy as np
import pytest

from evobot_sim.results import Blob, Json, Plot, Table, write_files
from evobot_sim.robot.model import RobotModel
from evobot_sim.robot.planner import GoalField, OccupancyGrid
from evobot_sim.robot.world import resolve_layout
from evobot_sim.studies.reach_distance import BINS_M, reach_by_distance
from evobot_sim.studies.replay import plan_replay, replay_files
from evobot_sim.studies.robot_config import RobotStudyConfig


def test_write_files_writes_every_kind_into_missing_folders_in_order(tmp_path):
    from evobot_sim import plots

    fig, ax = plots.plt.subplots()
    ax.plot([0, 1], [1, 0])
    files = [Plot(fig, tmp_path / "a" / "f.png", (Table(tmp_path / "a" / "f.csv", ["x"], [[0.1], [2]]),)),
             Table(tmp_path / "t.csv", ["k", "v"], [["a", 1.5]]),
             Json(tmp_path / "b" / "c" / "d.json", {"n": 3}),
             Blob(tmp_path / "e.bin", b"\x00\x01\xff")]
    paths = write_files(files)
    assert [p.relative_to(tmp_path).as_posix() for p in paths] == ["a/f.png", "a/f.csv", "t.csv", "b/c/d.json",
                                                                    "e.bin"]
    assert (tmp_path / "a" / "f.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "a" / "f.csv").read_text().splitlines() == ["x", "0.1", "2"]
    assert json.loads((tmp_path / "b" / "c" / "d.json").read_text()) == {"n": 3}
    assert (tmp_path / "e.bin").read_bytes() == b"\x00\x01\xff"
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["d.json", "e.bin", "f.csv", "f.png", "t.csv"]


def _source_rows(task, policy, starts):
    return [[task, policy, i, x, y, 0.0, bool(r), 10, -100.0, 0.0, 0.0] for i, (x, y, r) in enumerate(starts)]


def test_the_reach_table_comes_from_the_checks_results_not_from_files_in_the_folder(tmp_path):
    layout = resolve_layout("evobot")
    starts = [(0.3, 0.3, True), (0.9, 0.9, False), (1.5, 0.3, True), (0.3, 1.5, False)]
    checked = {"source_check": {"check": "source_policy", "episodes": _source_rows("S1", "stored", starts)},
               "planner_check": {"check": "planner", "episodes": [["T1", i, x, y, 0.0, bool(r), 5, 100.0, 0.0, 0.0]
                                                                  for i, (x, y, r) in enumerate(starts)]}}
    # a stale episode file of an own-goal check from an earlier study in the same folder: not read
    (tmp_path / "own_goal_check").mkdir()
    (tmp_path / "own_goal_check" / "source_check_episodes.csv").write_text("task,policy,start,x0,y0,yaw0,reached\n")
    table, files = reach_by_distance(checked, layout, tmp_path)
    assert set(table) == {"sources", "planner"}
    grid = OccupancyGrid(layout, RobotModel.load())
    for check, task in (("sources", "S1"), ("planner", "T1")):
        field = GoalField(grid, layout.goal(task).center)
        want = np.zeros((len(BINS_M) - 1, 2), int)
        for x, y, r in starts:
            b = int(np.searchsorted(np.array(BINS_M), field.path_length((x, y)), side="right") - 1)
            want[b] += (1, r)
        policy = "stored" if check == "sources" else "planner"
        assert [c[2:] for c in table[check][task][policy]] == want.tolist()
    assert [f.png.name for f in files] == ["reach_distance.png"]
    assert reach_by_distance({"source_check": None}, layout, tmp_path) == ({}, [])


def test_the_replay_is_a_job_only_for_a_run_that_kept_its_weights(tmp_path):
    cfg = RobotStudyConfig()
    assert plan_replay(cfg, None) == [] and plan_replay(cfg, {"return": [1.0]}) == []
    (job,) = plan_replay(cfg, {"weights_T1_run0": np.ones((5, 3))}, (tmp_path / "kb.npz", tmp_path / "w.npz"))
    assert job.kwargs["weights"] == np.ones((5, 3)).tolist() and job.kwargs["kb_path"] == str(tmp_path / "kb.npz")
    (plain,) = plan_replay(cfg, {"weights_T1_run0": np.ones((5, 3))})
    assert plain.kwargs["kb_path"] is None and plain.kwargs["sources_path"] is None


@pytest.mark.parametrize("video,stale", [("run.webm", "run.mp4"), ("run.mp4", "run.webm")])
def test_the_replays_files_are_its_frames_then_its_video_and_the_other_container_goes(tmp_path, video, stale):
    (tmp_path / stale).write_bytes(b"old")
    result = {"frame_015": np.frombuffer(b"b", np.uint8), "frame_000": np.frombuffer(b"a", np.uint8),
              "video": np.frombuffer(b"vid", np.uint8), "video_name": video}
    names, files = replay_files(tmp_path, result)
    assert names == ["frame_000.png", "frame_015.png", video]
    assert [f.data for f in files] == [b"a", b"b", b"vid"]
    assert not (tmp_path / stale).exists()
    assert replay_files(tmp_path, None) == ([], [])
