"""A robot target run part by part: an exclusive stopwatch around the calls of each part of the job.

:func:`timed_job` runs :func:`evobot_sim.studies.target_runs.target_job` with a timer around
the calls of each part (physics, EKF, features, learning, advice, ...; the table in
:mod:`evobot_sim.commands.bench_target`), each part's time exclusive of the parts it calls, so the
parts add up to the job; the timers are taken off afterwards, and the result is the plain job's.
``evobot-sim bench target`` prints it beside the raw physics loop.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from agents.exploration import advice_selection, strategies
from agents.qlearning.deferred import DeferredQLambda
from agents.qlearning.dense import ParallelQLambda
from agents.som.knowledge_base import KnowledgeBase

from evobot_sim.envs.evobot import EvoBotEnv
from evobot_sim.robot.body import RobotHandle
from evobot_sim.robot.drive import N_ACTIONS
from evobot_sim.robot.ekf_scalar import ScalarPoseMixin
from evobot_sim.robot.ekf_update import LeanEKF
from evobot_sim.robot.features import robot_spec
from evobot_sim.robot.localization import PoseEstimator
from evobot_sim.robot.sensors import IRSensors
from evobot_sim.robot.world import World
from evobot_sim.runner import file_sha256
from evobot_sim.studies import planner_check, target_runs

__all__ = ["PARTS", "Stopwatch", "random_kb", "timed_job"]

#: the parts in print order
PARTS = ("physics", "encoders", "EKF", "localisation", "noise draws", "IR model", "features", "obs + info",
         "env step rest", "resets", "task wrapper", "Q values", "learning", "advice + selection",
         "episode loop", "setup")


class Stopwatch:
    """Exclusive time per part: a timer opened inside another is taken off the outer one."""

    def __init__(self):
        self.seconds = dict.fromkeys(PARTS, 0.0)
        self.calls = dict.fromkeys(PARTS, 0)
        self._inner = [0.0]  # per open timer: the time of the timers opened inside it

    def wrap(self, fn, part: str):
        clock, inner, seconds, calls = time.perf_counter, self._inner, self.seconds, self.calls

        def timed(*args, **kwargs):
            inner.append(0.0)
            t = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = clock() - t
                seconds[part] += dt - inner.pop()
                inner[-1] += dt
                calls[part] += 1

        return timed


def _targets() -> list[tuple[object, str, str]]:
    """(owner, attribute, part) of every timed call."""
    out = [(World, "step", "physics"), (IRSensors, "true_distance_list", "physics"),
           (RobotHandle, "pose2d_and_frame", "physics"), (RobotHandle, "wheel_angle_pair", "encoders"),
           (LeanEKF, "predict", "EKF"), (LeanEKF, "update", "EKF"),
           (ScalarPoseMixin, "predict_odometry", "EKF"), (ScalarPoseMixin, "_scalar_updates", "EKF"),
           (PoseEstimator, "step", "localisation"), (PoseEstimator, "predict", "localisation"),
           (PoseEstimator, "correct", "localisation"),
           (EvoBotEnv, "_draws", "noise draws"), (EvoBotEnv, "_sense_ir", "IR model"),
           (EvoBotEnv, "_features", "features"), (EvoBotEnv, "_obs", "obs + info"), (EvoBotEnv, "_info", "obs + info"),
           (EvoBotEnv, "step", "env step rest"), (EvoBotEnv, "reset", "resets"),
           (target_runs._RobotTask, "step", "task wrapper"), (target_runs._RobotTask, "reset", "resets"),
           (target_runs._RobotTask, "features", "task wrapper"),
           (target_runs, "learn", "episode loop"), (target_runs, "make_env", "setup")]
    for cls in (ParallelQLambda, DeferredQLambda):
        out += [(cls, m, "Q values") for m in ("q", "q_task") if m in vars(cls)]
        out += [(cls, m, "learning") for m in ("update", "reset_traces", "_update_single") if m in vars(cls)]
    for mod in (strategies, advice_selection, planner_check):
        for cls in vars(mod).values():
            if isinstance(cls, type) and issubclass(cls, strategies.ExplorationStrategy):
                out += [(cls, m, "advice + selection") for m in ("select", "start_episode") if m in vars(cls)]
    return out


def timed_job(*args, **kwargs) -> tuple[dict, Stopwatch, float]:
    """``target_job(*args, **kwargs)`` with every part timed: (its result, the stopwatch, the job's seconds)."""
    watch, saved = Stopwatch(), []
    try:
        for owner, name, part in _targets():
            saved.append((owner, name, vars(owner)[name]))
            setattr(owner, name, watch.wrap(vars(owner)[name], part))
        t = time.perf_counter()
        out = watch.wrap(target_runs.target_job, "setup")(*args, **kwargs)
        return out, watch, time.perf_counter() - t
    finally:
        for owner, name, fn in reversed(saved):
            setattr(owner, name, fn)


def random_kb(path: Path, representation: str, nodes: int, seed: int) -> str:
    """A knowledge base built from ``nodes`` random weight vectors (the advice's cost does not depend on
    what they learned), saved at ``path``; returns its sha256."""
    spec = robot_spec(representation)
    kb = KnowledgeBase(N_ACTIONS, spec.n_features, fingerprint=spec.fingerprint, seed=seed)
    kb.build(np.random.default_rng(seed).random((nodes, N_ACTIONS * spec.n_features)))
    kb.save(path)
    return file_sha256(path)


