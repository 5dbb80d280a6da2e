"""Steps 2 and 3 of the robot study as files and jobs: the knowledge base, what every arm consults, its runs.

The discovered sources are named by their stimuli (:func:`source_names`); their learned
weights build the knowledge base with Algorithm 1, or join a saved one
(:func:`build_knowledge_base`).  Every file an arm consults is written before its jobs are
made, since a job is keyed by the content of the files it names
(:func:`evobot_sim.runner.job_key`; :func:`write_knowledge`): the knowledge base, the sources'
learned weights (``fixed_source``, :func:`write_source_weights`), and the arms' own knowledge
(:func:`write_arm_knowledge`: the own-goal sources, the unrelated goals' knowledge base, the
sources' successor features).  :func:`plan_target_jobs` makes one job per arm × run;
:func:`skipped_arms` says which arms have nothing to consult.
"""

from __future__ import annotations

import hashlib
import io
import time
from pathlib import Path

import numpy as np

from agents.features import FeatureSpec
from agents.io.atomic import atomic_write_bytes
from agents.som.knowledge_base import KnowledgeBase

from evobot_sim.robot.drive import N_ACTIONS
from evobot_sim.runner import Job
from evobot_sim.studies.robot_config import SFQL, RobotStudyConfig
from evobot_sim.studies.robot_sfql import write_source_sf
from evobot_sim.studies.target_runs import target_job

__all__ = ["build_knowledge_base", "plan_target_jobs", "skipped_arms", "source_names", "write_arm_knowledge",
           "write_knowledge", "write_source_weights"]

SOM_ARMS = ("som_advice", "som_advice_kb_update", "som_advice_zero", "som_advice_td")  # consult the knowledge base


def source_names(layout, patterns) -> list[str]:
    """A discovered pattern's name: the stimuli it holds, joined by "+" (e.g. "S1", "S1+S2")."""
    stim = [s.name for s in layout.stimuli]
    return ["+".join(s for s, b in zip(stim, p) if b > 0.5) for p in patterns]


def build_knowledge_base(W, base: KnowledgeBase | None, spec: FeatureSpec, cfg: RobotStudyConfig
                         ) -> tuple[KnowledgeBase, float]:
    """Algorithm 1 on the source tasks' weights ``W`` into a new knowledge base of the features ``spec``, or
    (continual learning) each task added to the saved ``base``; the knowledge base and the seconds it took."""
    kb = base if base is not None else KnowledgeBase(N_ACTIONS, spec.n_features, spec.fingerprint, cfg.gsom,
                                                     seed=cfg.seed, rule=cfg.growth_rule)
    t = time.perf_counter()
    if len(W) and kb.is_empty:
        kb.build(W)
    else:
        for w in W:  # continual learning: new source tasks join a saved knowledge base
            kb.add_task(w)
    return kb, time.perf_counter() - t


def write_source_weights(path: Path, W, names, patterns, arena: str, representation: str, fingerprint: str) -> None:
    """The source tasks' learned weights (not the SOM nodes), for ``evobot-sim source-check --weights``."""
    buf = io.BytesIO()
    np.savez(buf, weights=np.asarray(W), names=np.array(names, dtype=str), patterns=np.asarray(patterns),
             arena=np.array(arena), representation=np.array(representation), fingerprint=np.array(fingerprint))
    atomic_write_bytes(path, buf.getvalue())


def skipped_arms(strategies, n_sources: int, kb_empty: bool, kb_in: str | None) -> dict[str, str]:
    """The arms that cannot run, and why: without a source task found by the exploration, the
    fixed-source control and the successor-feature arms have nothing to reuse; without any
    knowledge (no source found and no ``--kb`` given, or an empty one), the SOM arms have no
    knowledge base to consult.  ε-greedy, greedy and the unrelated-knowledge control need neither."""
    no_kb = ("no knowledge base to advise: the exploration found no source task and "
             + ("the --kb file holds none" if kb_in else "no --kb was given"))
    out = {}
    for s in strategies:
        if s in SOM_ARMS and kb_empty:
            out[s] = no_kb
        elif n_sources == 0 and (s == "fixed_source" or s in SFQL):
            out[s] = "no source task found by the exploration to reuse"
    return out


def write_knowledge(cfg: RobotStudyConfig, out: Path, kb: KnowledgeBase, explored: dict, names, fingerprint: str,
                    arms) -> dict[str, Path]:
    """Step 2's files in ``out``: the knowledge base, the sources' learned weights and the arms' own knowledge;
    the file each of ``arms`` consults, by arm (:func:`write_arm_knowledge`)."""
    kb.save(out / "knowledge_base.npz")
    write_source_weights(out / "source_weights.npz", explored["weights"], names, explored["patterns"], cfg.arena,
                         cfg.representation, fingerprint)
    return write_arm_knowledge(cfg, out, out / "knowledge_base.npz", explored, names, fingerprint, arms)


def write_arm_knowledge(cfg: RobotStudyConfig, out: Path, kb_path: Path, explored: dict, names, fingerprint: str,
                        arms) -> dict[str, Path]:
    """The file each arm consults, by arm (the knowledge base at ``kb_path`` unless the arm needs its own);
    the arms' own files are written into ``out`` here."""
    kbs = {s: kb_path for s in arms}
    if "fixed_source" in arms:
        kbs["fixed_source"] = out / "source_weights.npz"
    if "own_goal_source" in arms:
        kbs["own_goal_source"] = out / "own_goal_weights.npz"
        write_source_weights(kbs["own_goal_source"], explored["weights_own_goal"], list(cfg.targets),
                             np.zeros((len(cfg.targets), 0)), cfg.arena, cfg.representation, fingerprint)
    if "unrelated_kb" in arms:
        W_u = explored["weights_unrelated"]
        kb_u = KnowledgeBase(N_ACTIONS, W_u.shape[1] // N_ACTIONS, fingerprint, cfg.gsom, seed=cfg.seed,
                             rule=cfg.growth_rule)
        kb_u.build(W_u)
        kbs["unrelated_kb"] = out / "knowledge_base_unrelated.npz"
        kb_u.save(kbs["unrelated_kb"])
    if any(s in SFQL for s in arms):  # the sources' successor features from step 1
        write_source_sf(out / "successor_features.npz", explored, names, cfg.targets, fingerprint, cfg.qlambda.gamma)
        kbs.update({s: out / "successor_features.npz" for s in arms if s in SFQL})
    return kbs


def plan_target_jobs(cfg: RobotStudyConfig, arms, kbs: dict[str, Path], names) -> list[Job]:
    """One job per arm × run (× source, for fixed_source), each naming the file it consults (``kbs``, by arm)."""
    def sha(p: Path) -> str:  # jobs are keyed by the KB they use (and by every file's content: runner.job_key)
        return hashlib.sha256(p.read_bytes()).hexdigest()[:16]

    jobs = []
    for s in arms:
        for src in (range(len(names)) if s == "fixed_source" else [-1]):
            label = f"fixed_source:{names[src]}" if src >= 0 else s
            extra = {"source": src} if src >= 0 else {}
            jobs += [Job(target_job, {"cfg": cfg.to_dict(), "strategy": s, "run": r, "kb_path": str(kbs[s]),
                                       "kb_sha": sha(kbs[s]), **extra}, f"{label}:{r}") for r in range(cfg.runs)]
    return jobs
