"""Run independent jobs on a local process pool or on Ray, with on-disk results so a killed sweep resumes.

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

Progress: one bar counts finished jobs; a job that declares ``units`` (e.g. its
episodes) and calls :func:`report_progress` as it goes also moves a second bar, so an
hour-long job is not silent (every backend; on Ray the counts go through a small actor).
Reporting never changes a result.

Time: :func:`run_jobs` can also say where the time went (``times``: one :class:`JobTime` per
job, its wall and CPU seconds where it ran, zero for a job loaded from the cache).  The
seconds ride back with the result and are taken off it before it is cached or returned.

Results are identical whatever the backend and the number of workers: every job seeds its
own generator from its kwargs, jobs never share state, and results are returned in job
order.  ``tests/test_paper2d_runner.py`` checks 1 vs 2 workers and process vs Ray,
``tests/test_ray_cluster.py`` a two-node Ray cluster.

Backends
--------
``"process"``
    :class:`concurrent.futures.ProcessPoolExecutor` (fork on Linux) whose workers set
    OpenBLAS to one thread; with one worker, jobs run in this process, also with one
    BLAS thread.  Two single-threaded workers use the two cores (threaded BLAS in each
    would oversubscribe them), and single-threaded BLAS gives the same bits everywhere:
    measured, threaded BLAS in the main process changed GSOM node weights in the 16th
    digit.  (:mod:`evobot_sim.blas_threads` sets the thread count.)
``"ray"``
    :mod:`evobot_sim.ray_backend`: one remote task per job, at most ``workers`` in
    flight, on a private local Ray (``ray.init(address="local", num_cpus=workers)``,
    whatever cluster the machine has recorded) or, given ``ray_address`` (the
    ``--ray-address`` flag) or ``RAY_ADDRESS``, on that existing cluster; or on the Ray
    this process is already connected to.  Results are cached by the driver as above;
    a job whose worker dies is retried.  Ray is the optional extra
    ``pip install 'evobot-sim[ray]'``; without it this backend raises
    :class:`~evobot_sim.errors.InputError`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

from agents.io.atomic import atomic_write_bytes
from agents.io.npz import npz_bytes

from evobot_sim.blas_threads import one_blas_thread, single_threaded_blas
from evobot_sim.errors import InputError

__all__ = ["Job", "JobTime", "job_key", "code_version", "file_sha256", "run_jobs", "report_progress", "BACKENDS", "ray_available", "single_threaded_blas",
           "ray_session"]

BACKENDS = ("process", "ray")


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


_SECONDS = "__job_seconds__"  # the key a result carries its job's (wall, CPU) seconds under, back to run_jobs


@dataclass(frozen=True)
class JobTime:
    """A job's seconds where it ran (wall and CPU; both 0 when it came from the cache)."""

    label: str
    wall_s: float
    cpu_s: float
    cached: bool


def _call(job: Job) -> dict:
    t, c = time.perf_counter(), time.process_time()
    res = job.fn(**job.kwargs)
    return {**res, _SECONDS: [time.perf_counter() - t, time.process_time() - c]}


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


_PROGRESS: Callable[[int], None] | None = None  # where report_progress counts, while jobs run


def report_progress(n: int = 1) -> None:
    """Count ``n`` finished work units of the running job (a no-op when nobody listens)."""
    if _PROGRESS is not None:
        _PROGRESS(n)


def _shared_adder(counter) -> Callable[[int], None]:
    def add(n: int) -> None:
        with counter.get_lock():
            counter.value += n

    return add


def _worker_init(counter=None) -> None:
    global _PROGRESS
    _PROGRESS = None if counter is None else _shared_adder(counter)
    one_blas_thread()


def _call_single(job: Job) -> dict:
    with single_threaded_blas():
        return _call(job)


def _run_process(jobs: list[Job], todo: list[int], workers: int, finish, units_bar=None) -> None:
    """The jobs on a process pool.  Interrupted (Ctrl-C) or failing, the pool is ended at once:
    queued jobs cancelled, running workers terminated (:func:`_end_pool`); every job that had
    finished is already in the cache, so a rerun resumes from there."""
    counter = multiprocessing.Value("q", 0) if units_bar is not None else None
    pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), initializer=_worker_init, initargs=(counter,))
    try:
        pending = {pool.submit(_call, jobs[i]): i for i in todo}
        while pending:
            done, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for f in done:
                finish(pending.pop(f), f.result())
            if counter is not None:
                units_bar.update(counter.value - units_bar.n)
    except BaseException:
        _end_pool(pool)
        raise
    pool.shutdown(wait=True)


def _end_pool(pool: ProcessPoolExecutor, grace_s: float = 1.0, reap_s: float = 30.0) -> None:
    """Stop ``pool`` without waiting for its jobs: cancel the queued ones, terminate the workers
    (SIGTERM, then SIGKILL after ``grace_s``), and let the executor wind down.  A killed worker
    is waited for until it is gone (at most ``reap_s``): tearing down a large process can take
    longer than ``grace_s`` on a loaded machine, and none may outlive the run.

    The executor's own manager thread joins the same workers when it sees them die, so the two
    threads race for each ``waitpid``: the loser reads "no such child" and, until the winner
    records the exit code, a dead worker still counts as a live child.  Waiting for the manager
    thread to finish (it returns once it has joined every worker) closes that window."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(grace_s)
        if p.is_alive():
            p.kill()
            p.join(reap_s)
    if manager is not None:
        manager.join(reap_s)


def _call_counted(job: Job, report: Callable[[int], None] | None) -> dict:
    """A job on a Ray worker: its :func:`report_progress` counts go to ``report``; one BLAS thread."""
    global _PROGRESS
    _PROGRESS = report
    try:
        return _call_single(job)
    finally:
        _PROGRESS = None


def _run_ray(jobs: list[Job], todo: list[int], workers: int, finish, cache: Path | None = None, units_bar=None,
             address: str | None = None) -> None:
    from evobot_sim.ray_backend import run_on_ray

    run_on_ray(jobs, todo, workers, finish, version=code_version, call=_call_counted, key_of=job_key,
               blas=single_threaded_blas, cache=cache, units_bar=units_bar, address=address)


def ray_session(backend: str, address: str | None, workers: int):
    """One Ray connection for a whole command, so its sweeps share it (:func:`evobot_sim.ray_backend.session`).

    A no-op for ``backend="process"`` (where an ``address`` is an :class:`InputError`).
    """
    from evobot_sim.ray_backend import session

    return session(backend, address, workers, blas=single_threaded_blas)


def run_jobs(jobs: list[Job], folder: str | Path | None = None, workers: int = 2,
             progress: bool = True, desc: str = "jobs", backend: str = "process", unit: str = "units",
             ray_address: str | None = None, times: list[JobTime] | None = None) -> list[dict]:
    """Run ``jobs`` (resuming from ``folder/jobs`` if given) and return their results in order.

    Jobs are submitted in list order (put the longest first).  ``unit`` names what the
    jobs' ``units`` count (the second bar).  With one worker (or one
    job to do) they run in this process; every job runs with one BLAS thread
    (:func:`single_threaded_blas`), wherever it runs.  ``ray_address`` (``backend="ray"``
    only): the cluster to run on (see :mod:`evobot_sim.ray_backend`); None: ``RAY_ADDRESS``,
    else a private local Ray.  ``times``: a list that gets one :class:`JobTime` per job, in job order.
    """
    global _PROGRESS
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if ray_address and backend != "ray":
        raise InputError(f"--ray-address {ray_address}: needs --backend ray")
    results: list[dict | None] = [None] * len(jobs)
    cache = Path(folder) / "jobs" if folder is not None else None
    todo = []
    for i, job in enumerate(jobs):
        if cache is not None and (cache / f"{job_key(job)}.npz").exists():
            results[i] = _load(cache / f"{job_key(job)}.npz")
        if results[i] is None:
            todo.append(i)
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc=desc, disable=not progress, leave=False)
    units = sum(jobs[i].units for i in todo)
    units_bar = (tqdm(total=units, desc=f"{desc} ({unit})", unit=unit[:-1] if unit.endswith("s") else unit,
                      leave=False, position=1)
                 if progress and units else None)

    seconds: dict[int, list] = {}

    def finish(i: int, res: dict) -> None:
        seconds[i] = res.pop(_SECONDS, [0.0, 0.0])
        results[i] = res
        if cache is not None:
            _save(cache / f"{job_key(jobs[i])}.npz", res)
        bar.update(1)

    if backend == "ray" and todo:
        _run_ray(jobs, todo, workers, finish, cache, units_bar, ray_address)
    elif workers == 1 or len(todo) == 1:
        _PROGRESS = None if units_bar is None else units_bar.update
        try:
            with single_threaded_blas():
                for i in todo:
                    finish(i, _call(jobs[i]))
        finally:
            _PROGRESS = None
    elif todo:
        _run_process(jobs, todo, workers, finish, units_bar)
    if units_bar is not None:
        units_bar.close()
    bar.close()
    if times is not None:
        times += [JobTime(job.label, *map(float, seconds.get(i, [0.0, 0.0])), i not in seconds)
                  for i, job in enumerate(jobs)]
    return results  # type: ignore[return-value]
