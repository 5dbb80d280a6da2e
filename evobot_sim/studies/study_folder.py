"""A finished robot study's folder, read back: the source weights its exploration learned.

Used by ``evobot-sim source-check --study-dir`` to check a study's stored source policies
again (:mod:`evobot_sim.studies.source_check`) without rerunning the exploration.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from evobot_sim.errors import InputError
from evobot_sim.robot.world import resolve_layout
from evobot_sim.runner import Job, _load, job_key
from evobot_sim.studies.robot_config import RobotStudyConfig
from evobot_sim.studies.robot_exploration import explore_job
from evobot_sim.studies.study_jobs import source_names

__all__ = ["weights_from_study"]


def _read(path: Path) -> dict | None:
    if path.name != "source_weights.npz":
        return _load(path)  # a cached job result
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in ("weights", "patterns") if k in z.files}
    except (OSError, ValueError, EOFError):
        return None


def weights_from_study(folder) -> tuple[np.ndarray, list[str], dict]:
    """The explored source weights of a robot study folder, their names and the env options it used.

    Reads ``summary.json`` (the study's config) and the source weights the study saved,
    ``source_weights.npz``; a folder written before that file existed is read from the
    exploration job's cached result ``jobs/<key>.npz`` (arrays ``weights``, ``patterns``),
    the key being the one :func:`evobot_sim.runner.job_key` gives that config's exploration job.

    Returns
    -------
    weights : (T, A·F)
    names : list of str (stimuli joined by "+", as the study names them)
    study : dict with ``arena`` and ``env_kwargs`` (physics, control_hz, localization_profile,
        and representation when the config has one)
    """
    d = Path(folder)
    try:
        summary = json.loads((d / "summary.json").read_text())
        cfg = RobotStudyConfig.from_dict(summary["config"])
    except FileNotFoundError:
        raise InputError(f"{d}: no summary.json (not a finished robot study folder)") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{d / 'summary.json'}: not a robot study summary: {' '.join(str(exc).split())}") from None
    saved = d / "source_weights.npz"
    path = saved if saved.is_file() else d / "jobs" / f"{job_key(Job(explore_job, {'cfg': cfg.to_dict()}))}.npz"
    res = _read(path) if path.is_file() else None
    if res is None or "weights" not in res or "patterns" not in res:
        raise InputError(f"{path}: the source weights of this study are missing or unreadable")
    names = source_names(resolve_layout(cfg.arena), np.asarray(res["patterns"]))
    env_kwargs = {"physics": cfg.physics, "control_hz": cfg.control_hz, "localization_profile": cfg.localization}
    if getattr(cfg, "representation", None) is not None:
        env_kwargs["representation"] = cfg.representation
    return np.asarray(res["weights"], float), names, {"arena": cfg.arena, "env_kwargs": env_kwargs}
