"""The planner as a positive control of the robot study (Section 4.2): its own reach rate, and its advice.

:class:`evobot_sim.robot.planner.Planner` drives to the target's goal along an A* path on the
arena's inflated occupancy grid (pure pursuit on the EKF estimate, the gating respected).

Reach check (:func:`plan_planner_check`)
    the planner alone, one job per target, from the source check's random starts
    (:func:`evobot_sim.studies.source_check._start_seeds`: the same ``reset(seed=...)`` per
    start, so the same poses as the own-goal sources' and the random weights' episodes), for
    ``horizon_s`` simulated seconds each: reach rate (95 % Wilson), steps to the goal, the
    share of steps "close" and held.
Advice (:class:`PlannerAdvice`, the ``planner_advice`` arm)
    Algorithm 2 with the planner in the SOM's place: with probability ε the action is the
    planner's for the current estimate and safe actions, otherwise the learner's greedy one
    (the same draws as :class:`agents.exploration.strategies.SOMAdvice`: one uniform per step,
    then greedy ties).  A protocol that cannot tell it from ε-greedy cannot tell goal transfer.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.exploration.strategies import ADVICE, GREEDY, Decision, ExplorationStrategy, greedy_actions

from evobot_sim.results import Json, Table, write_files
from evobot_sim.robot.planner import Planner
from evobot_sim.runner import Job
from evobot_sim.studies.source_check import _start_seeds, wilson

__all__ = ["PlannerAdvice", "plan_planner_check", "planner_report_files", "write_planner_report"]


class PlannerAdvice(ExplorationStrategy):
    """ε-advice from a :class:`~evobot_sim.robot.planner.Planner`; ``info()`` gives the env's current info dict."""

    name = "planner_advice"

    def __init__(self, planner: Planner, epsilon: float, info):
        self.planner, self.epsilon, self._info = planner, float(epsilon), info

    def select(self, q, W, phi, rng):
        B = q.shape[0]
        a = greedy_actions(q, rng)
        advise = rng.random(B) < self.epsilon
        if advise.any():
            info = self._info()
            a = np.where(advise, self.planner.act(info["estimate"], info["safe_mask"]), a)
        return Decision(a, np.where(advise, ADVICE, GREEDY).astype(np.int8), np.full(B, -1), np.full(B, np.nan))

    def describe(self):
        return {"name": self.name, "epsilon": self.epsilon}


def _planner_job(task: str, arena, n_starts: int, horizon_steps: int, seed: int, env_kwargs: dict) -> dict:
    """``n_starts`` episodes of the planner on one task, from the source check's starts."""
    from evobot_sim.envs.evobot import EvoBotEnv

    env = EvoBotEnv(arena=arena, task=task, tasks=(), terminate_on_goal=True, max_episode_steps=horizon_steps,
                    **env_kwargs)
    planner = Planner.for_task(env.layout, task, control_hz=env.timing.control_hz)
    out = {k: np.zeros(n_starts) for k in ("return", "steps", "close_share", "held_share")}
    out["reached"], out["start"] = np.zeros(n_starts, bool), np.zeros((n_starts, 3))
    try:
        for i, s in enumerate(_start_seeds(seed, n_starts)):
            _, info = env.reset(seed=s)
            out["start"][i] = info["pose"]
            ret, n_close, n_held, t, term = 0.0, 0, 0, 0, False
            for t in range(1, horizon_steps + 1):
                _, r, term, trunc, info = env.step(planner.act(info["estimate"], info["safe_mask"]))
                ret, n_close, n_held = ret + r, n_close + (info["close"] or info["held"]), n_held + info["held"]
                if term or trunc:
                    break
            out["return"][i], out["steps"][i], out["reached"][i] = ret, t, bool(term)
            out["close_share"][i], out["held_share"][i] = n_close / t, n_held / t
    finally:
        env.close()
    return out


@dataclass
class PlannerCheckPlan:
    """The planner check's jobs (one per target); :meth:`result` summarises them."""

    config: dict
    names: list
    jobs: list

    def result(self, results: list[dict]) -> dict:
        tasks, episodes = {}, []
        for n, res in zip(self.names, results):
            k, m = int(res["reached"].sum()), len(res["reached"])
            lo, hi = wilson(k, m)
            tasks[n] = {"reach_rate": round(k / m, 4), "reach_ci95_wilson": [round(lo, 4), round(hi, 4)], "reached": k,
                        "starts": m, "mean_return": round(float(res["return"].mean()), 2),
                        "mean_steps_to_goal": round(float(res["steps"][res["reached"]].mean()), 2) if k else None,
                        "close_share": round(float(res["close_share"].mean()), 4),
                        "held_share": round(float(res["held_share"].mean()), 4)}
            episodes += [[n, i, *res["start"][i].tolist(), bool(res["reached"][i]), int(res["steps"][i]),
                          float(res["return"][i]), float(res["close_share"][i]), float(res["held_share"][i])]
                         for i in range(m)]
        return {"check": "planner", "config": self.config, "tasks": tasks, "episodes": episodes}


def plan_planner_check(names, arena="evobot", n_starts: int = 40, horizon_s: float = 60.0, seed: int = 0,
                       env_kwargs: dict | None = None) -> PlannerCheckPlan:
    """The planner's reach check on the goals ``names`` of ``arena`` (module docstring); nothing runs."""
    env_kwargs = dict(env_kwargs or {})
    steps = max(1, round(horizon_s * float(env_kwargs.get("control_hz", 3.0))))
    config = {"arena": str(arena), "n_starts": int(n_starts), "horizon_s": float(horizon_s), "seed": int(seed),
              "horizon_steps": steps, "env_kwargs": env_kwargs}
    jobs = [Job(_planner_job, {"task": n, "arena": arena, "n_starts": int(n_starts), "horizon_steps": steps,
                               "seed": int(seed), "env_kwargs": env_kwargs}, f"planner:{n}") for n in names]
    return PlannerCheckPlan(config, [str(n) for n in names], jobs)


def lines(result: dict) -> list[str]:
    c = result["config"]
    out = [f"planner check: {c['n_starts']} starts x {c['horizon_s']:g} s (the source check's starts)"]
    for n, t in result["tasks"].items():
        lo, hi = t["reach_ci95_wilson"]
        out.append(f"  {n}: reach {t['reach_rate']:.2f} (95% Wilson [{lo:.2f}, {hi:.2f}]), "
                   f"{t['mean_steps_to_goal']} steps to the goal, held share {t['held_share']:.3f}")
    return out


def write_planner_report(result: dict, out) -> list[Path]:
    """:func:`planner_report_files`, written; their paths."""
    return write_files(planner_report_files(result, out))


def planner_report_files(result: dict, out) -> list:
    """``planner_check_episodes.csv`` and ``planner_check.json`` in ``out``, to write
    (:func:`evobot_sim.results.write_files`)."""
    out = Path(out)
    return [Table(out / "planner_check_episodes.csv", ["task", "start", "x0", "y0", "yaw0", "reached", "steps",
                                                       "return", "close_share", "held_share"], result["episodes"]),
            Json(out / "planner_check.json", {k: v for k, v in result.items() if k != "episodes"})]
