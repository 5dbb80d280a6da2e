"""Jobs and their cache: what a job's result depends on, and the result files.

A *job* is a picklable ``(function, kwargs)`` pair whose result is a dict of numpy arrays
and JSON-able values.  Each job has a key (:func:`job_key`): a hash of everything its
result depends on —

* the function's name and its kwargs (which include the seed and the whole config);
* the **content** (SHA-256) of every file its kwargs name: any string in the kwargs, at
  any depth, that is the path of an existing file (an arena ``.toml`` given by path, a
  knowledge base, a weights file), so editing such a file in place recomputes the jobs
  that read it and only those;
* the **code version** (:func:`code_version`): a hash of the sources of ``agents``,
  ``arena`` and ``evobot_sim`` and of the data they ship (packaged arenas, the URDF, the
  fitted parameters), and the versions of the packages that shape results (numpy,
  pybullet, filterpy, gymnasium).

A finished job's result is written atomically to ``<folder>/jobs/<key>.npz`` as soon as it
arrives; a later run with the same folder loads it instead of recomputing, and a job with
any changed input gets a different key, so stale results are never reused.

The functions here are re-exported by :mod:`evobot_sim.runner`, which runs the jobs.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from agents.io.atomic import atomic_write_bytes
from agents.io.npz import npz_bytes

__all__ = ["Job", "job_key", "code_version", "file_sha256"]


@dataclass(frozen=True)
class Job:
    fn: Callable[..., dict]
    kwargs: dict
    label: str = ""
    units: int = 0  # work units the job reports through report_progress (0: none); not in its key


_RESULT_PACKAGES = ("numpy", "pybullet", "filterpy", "gymnasium")


def _digest_tree(roots: list[Path], patterns: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    for root in roots:
        for pat in patterns:
            for f in sorted(root.rglob(pat)):
                if "__pycache__" in f.parts:
                    continue
                h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Hash of the three packages' sources and shipped data, and of the result-shaping package versions."""
    from importlib import metadata, util

    roots = []
    for pkg in ("agents", "arena", "evobot_sim", "evobot_sim.assets"):
        spec = util.find_spec(pkg)
        roots += [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []
    versions = []
    for name in _RESULT_PACKAGES:
        try:
            versions.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name}=none")
    return _digest_tree(roots, ("*.py", "*.toml", "*.urdf", "*.json")) + ";" + ",".join(versions)


def file_sha256(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _files_in(obj, out: set[str]) -> set[str]:
    """Every string in ``obj`` (dicts, lists, at any depth) that is the path of an existing file."""
    if isinstance(obj, str):
        if obj and len(obj) < 4096 and os.path.isfile(obj):
            out.add(obj)
    elif isinstance(obj, dict):
        for v in obj.values():
            _files_in(v, out)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _files_in(v, out)
    return out


def job_key(job: Job) -> str:
    """The job's cache key: function, kwargs, the content of every file they name, and the code version."""
    files = {f: file_sha256(f) for f in sorted(_files_in(job.kwargs, set()))}
    blob = json.dumps({"fn": f"{job.fn.__module__}.{job.fn.__qualname__}", "kwargs": job.kwargs, "files": files,
                       "code": code_version()}, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:20]


def _save(path: Path, result: dict) -> None:
    arrays = {k: np.asarray(v) for k, v in result.items() if isinstance(v, np.ndarray)}
    meta = {k: v for k, v in result.items() if not isinstance(v, np.ndarray)}
    atomic_write_bytes(path, npz_bytes(__meta__=np.array(json.dumps(meta, default=str)), **arrays))


def _load(path: Path) -> dict | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files if k != "__meta__"}
            out.update(json.loads(str(z["__meta__"])))
        return out
    except Exception:  # a damaged cache entry is recomputed, never trusted
        return None
