"""Steps 2 and 3 of the robot study as files and jobs: the knowledge base, what every arm consults, its runs.

The discovered sources are named by their stimuli (:func:`source_names`); :func:`skipped_arms`
says which arms have nothing to consult.  :func:`knowledge` is step 2: the sources' learned
weights build the knowledge base with Algorithm 1, or join a saved one, and it returns every
file an arm consults, as bytes to write: the knowledge base, the sources' learned weights
(``fixed_source``, :func:`source_weights_file`), and the arms' own knowledge
(:func:`arm_files`: the own-goal sources, the unrelated goals' knowledge base, the sources'
successor features).  :func:`plan_target_jobs` makes one job per arm × run, keyed by the
content of the file it consults; the files are written before the jobs run
(:func:`evobot_sim.runner.job_key` reads them).
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np

from agents.features import FeatureSpec
from agents.io.npz import npz_bytes
from agents.som.knowledge_base import KnowledgeBase

from evobot_sim.results import Blob, write_files
from evobot_sim.robot.drive import N_ACTIONS
from evobot_sim.runner import Job
from evobot_sim.studies.robot_config import SFQL, RobotStudyConfig
from evobot_sim.studies.robot_sfql import source_sf_file
from evobot_sim.studies.target_runs import target_job

__all__ = ["arm_files", "knowledge", "plan_target_jobs", "skipped_arms", "source_names", "source_weights_file",
           "write_arm_knowledge", "write_source_weights"]

SOM_ARMS = ("som_advice", "som_advice_kb_update", "som_advice_zero", "som_advice_td")  # consult the knowledge base


def source_names(layout, patterns) -> list[str]:
    """A discovered pattern's name: the stimuli it holds, joined by "+" (e.g. "S1", "S1+S2")."""
    stim = [s.name for s in layout.stimuli]
    return ["+".join(s for s, b in zip(stim, p) if b > 0.5) for p in patterns]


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


def knowledge(cfg: RobotStudyConfig, out: Path, base: KnowledgeBase | None, spec: FeatureSpec, explored: dict,
              names, arms) -> tuple[KnowledgeBase, float, dict[str, Path], list[Blob]]:
    """Step 2: Algorithm 1 on the source tasks' weights into a new knowledge base of the features ``spec``, or
    (continual learning) each task added to the saved ``base``; the knowledge base, the seconds it took, the file
    each of ``arms`` consults (by arm) and the files to write into ``out`` (the knowledge base, the sources'
    learned weights, the arms' own)."""
    W = explored["weights"]
    sources = source_weights_file(out / "source_weights.npz", W, names, explored["patterns"], cfg.arena,
                                  cfg.representation, spec.fingerprint)
    kbs, files = arm_files(cfg, out, out / "knowledge_base.npz", explored, names, spec.fingerprint, arms)
    kb = base if base is not None else KnowledgeBase(N_ACTIONS, spec.n_features, spec.fingerprint, cfg.gsom,
                                                     seed=cfg.seed, rule=cfg.growth_rule)
    t = time.perf_counter()
    if len(W) and kb.is_empty:
        kb.build(W)
    else:
        for w in W:  # continual learning: new source tasks join a saved knowledge base
            kb.add_task(w)
    t_kb = time.perf_counter() - t
    return kb, t_kb, kbs, [Blob(out / "knowledge_base.npz", kb.to_bytes()), sources, *files]


def source_weights_file(path: Path, W, names, patterns, arena: str, representation: str, fingerprint: str) -> Blob:
    """The source tasks' learned weights (not the SOM nodes), for ``evobot-sim source-check --weights``."""
    return Blob(Path(path), npz_bytes(weights=np.asarray(W), names=np.array(names, dtype=str),
                                      patterns=np.asarray(patterns), arena=np.array(arena),
                                      representation=np.array(representation), fingerprint=np.array(fingerprint)))


def write_source_weights(path: Path, W, names, patterns, arena: str, representation: str, fingerprint: str) -> None:
    """:func:`source_weights_file`, written."""
    write_files([source_weights_file(path, W, names, patterns, arena, representation, fingerprint)])


def arm_files(cfg: RobotStudyConfig, out: Path, kb_path: Path, explored: dict, names, fingerprint: str,
              arms) -> tuple[dict[str, Path], list[Blob]]:
    """The file each arm consults, by arm (the knowledge base at ``kb_path`` unless the arm needs its own), and
    the arms' own files to write into ``out``."""
    kbs, files = {s: kb_path for s in arms}, []
    if "fixed_source" in arms:
        kbs["fixed_source"] = out / "source_weights.npz"
    if "own_goal_source" in arms:
        kbs["own_goal_source"] = out / "own_goal_weights.npz"
        files.append(source_weights_file(kbs["own_goal_source"], explored["weights_own_goal"], list(cfg.targets),
                                         np.zeros((len(cfg.targets), 0)), cfg.arena, cfg.representation, fingerprint))
    if any(s in SFQL for s in arms):  # the sources' successor features from step 1
        kbs.update({s: out / "successor_features.npz" for s in arms if s in SFQL})
        files.append(source_sf_file(out / "successor_features.npz", explored, names, cfg.targets, fingerprint,
                                    cfg.qlambda.gamma))
    if "unrelated_kb" in arms:
        W_u = explored["weights_unrelated"]
        kb_u = KnowledgeBase(N_ACTIONS, W_u.shape[1] // N_ACTIONS, fingerprint, cfg.gsom, seed=cfg.seed,
                             rule=cfg.growth_rule)
        kb_u.build(W_u)
        kbs["unrelated_kb"] = out / "knowledge_base_unrelated.npz"
        files.append(Blob(kbs["unrelated_kb"], kb_u.to_bytes()))
    return kbs, files


def write_arm_knowledge(cfg: RobotStudyConfig, out: Path, kb_path: Path, explored: dict, names, fingerprint: str,
                        arms) -> dict[str, Path]:
    """:func:`arm_files`, written; the file each arm consults, by arm."""
    kbs, files = arm_files(cfg, out, kb_path, explored, names, fingerprint, arms)
    write_files(files)
    return kbs


def plan_target_jobs(cfg: RobotStudyConfig, arms, kbs: dict[str, Path], names, files=()) -> list[Job]:
    """One job per arm × run (× source, for fixed_source), each naming the file it consults (``kbs``, by arm):
    its content is in ``files`` (blobs not written yet, :class:`~evobot_sim.results.Blob`) or on disk."""
    content = {f.path: f.data for f in files}

    def sha(p: Path) -> str:  # jobs are keyed by the KB they use (and by every file's content: runner.job_key)
        return hashlib.sha256(content[p] if p in content else p.read_bytes()).hexdigest()[:16]

    jobs = []
    for s in arms:
        for src in (range(len(names)) if s == "fixed_source" else [-1]):
            label = f"fixed_source:{names[src]}" if src >= 0 else s
            extra = {"source": src} if src >= 0 else {}
            jobs += [Job(target_job, {"cfg": cfg.to_dict(), "strategy": s, "run": r, "kb_path": str(kbs[s]),
                                       "kb_sha": sha(kbs[s]), **extra}, f"{label}:{r}") for r in range(cfg.runs)]
    return jobs
