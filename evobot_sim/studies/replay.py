"""A study's replay: a short greedy rollout of run 0's learned weights for the first target, as a video and frames.

It drives an EvoBot in PyBullet like the runs it shows, so it is a job like them
(:func:`plan_replay` makes it, :func:`evobot_sim.runner.run_jobs` runs and caches it): the
frames and the video come back as bytes (:func:`replay_job`), which the report writes with
its other files (:func:`replay_files`).  A SOM arm's replay shows the knowledge base beside
the arena, each node coloured by its most similar source and the winner node of the
replayed weights marked (:class:`evobot_sim.render_panel.SomPanel`).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from agents.som.knowledge_base import KnowledgeBase

from evobot_sim.results import Blob
from evobot_sim.runner import Job
from evobot_sim.studies.robot_config import RobotStudyConfig

__all__ = ["FRAME_EVERY", "plan_replay", "replay_files", "replay_job"]

FRAME_EVERY = 15  #: a PNG frame every this many control steps
VIDEOS = ("run.mp4", "run.webm")  #: the containers :func:`evobot_sim.render.browser_video` may pick


def plan_replay(cfg: RobotStudyConfig, run: dict | None, panel: tuple[Path, Path] | None = None,
                steps: int = 45) -> list[Job]:
    """The replay's job (none when ``run`` kept no weights): ``run`` is a target run's result, ``panel`` the
    knowledge base's and the source weights' files for a SOM arm's run."""
    if run is None or "weights_T1_run0" not in run:
        return []
    kb_path, sources_path = (None, None) if panel is None else map(str, panel)
    return [Job(replay_job, {"cfg": cfg.to_dict(), "weights": np.asarray(run["weights_T1_run0"]).tolist(),
                             "kb_path": kb_path, "sources_path": sources_path, "steps": int(steps)}, "replay")]


def replay_job(cfg: dict, weights, kb_path: str | None = None, sources_path: str | None = None,
               steps: int = 45) -> dict:
    """Up to ``steps`` greedy control steps of ``weights`` on the first target from the study's seed; the video
    (``video``, bytes as uint8, named ``video_name``) and a PNG every :data:`FRAME_EVERY` steps (``frame_<i>``)."""
    # the PyBullet env, OpenCV and the panel's drawing: in the job that renders (evobot_sim.commands)
    from evobot_sim.envs.evobot import EvoBotEnv
    from evobot_sim.render import browser_video, encode_png
    from evobot_sim.render_panel import SomPanel

    c = RobotStudyConfig.from_dict(cfg)
    W = np.asarray(weights, float)
    env = EvoBotEnv(arena=c.arena, task=c.targets[0], tasks=(), physics=c.physics, render_mode="rgb_array",
                    localization_profile=c.localization, representation=c.representation)
    if kb_path is not None:
        kb = KnowledgeBase.load(kb_path)
        with np.load(sources_path, allow_pickle=False) as z:
            W_src, names = z["weights"], [str(n) for n in z["names"]]
        env.som_panel = SomPanel.from_weights(kb.nodes, kb.side, W_src, names, winner=kb.winner(W.ravel())[0])
    out = {}
    try:
        _, info = env.reset(seed=c.seed)
        with tempfile.TemporaryDirectory() as tmp:
            with browser_video(tmp, "run", fps=c.control_hz, size=env.render_size) as video:
                for i in range(steps):
                    frame = env.render()
                    video.write(frame)
                    if i % FRAME_EVERY == 0:
                        out[f"frame_{i:03d}"] = np.frombuffer(encode_png(frame), np.uint8)
                    _, _, term, trunc, info = env.step(int(np.argmax(W @ info["features"])))
                    if term or trunc:
                        break
            out["video"] = np.frombuffer(video.path.read_bytes(), np.uint8)
            out["video_name"] = video.path.name
    finally:
        env.close()
    return out


def replay_files(out: Path, result: dict | None) -> tuple[list[str], list]:
    """The replay's file names (frames, then the video) and its files to write into ``out``; an older run's
    video in the other container is removed."""
    if result is None:
        return [], []
    frames = sorted(k for k in result if k.startswith("frame_"))
    files = [Blob(out / f"{k}.png", result[k].tobytes()) for k in frames]
    files.append(Blob(out / result["video_name"], result["video"].tobytes()))
    for other in set(VIDEOS) - {result["video_name"]}:
        (out / other).unlink(missing_ok=True)
    return [f.path.name for f in files], files
