"""Run independent jobs on a local process pool or on Ray, with on-disk results so a killed sweep resumes.

A *job* is a picklable ``(function, kwargs)`` pair whose result is a dict of numpy arrays
and JSON-able values, cached under its key (:mod:`evobot_sim.job_cache`: the function, its
kwargs, the content of every file they name, and the code version), so stale results are
never reused and a killed sweep resumes.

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

import itertools
import multiprocessing
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from tqdm.auto import tqdm


from evobot_sim.blas_threads import one_blas_thread, single_threaded_blas
from evobot_sim.errors import InputError
from evobot_sim.job_cache import Job, _digest_tree, _load, _save, code_version, file_sha256, job_key  # noqa: F401

__all__ = ["Job", "JobTime", "job_key", "code_version", "file_sha256", "run_jobs", "run_jobs_then", "report_progress", "BACKENDS", "ray_available", "single_threaded_blas",
           "ray_session"]

BACKENDS = ("process", "ray")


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


def _run_process(jobs: list[Job], todo: list[int], workers: int, finish, units_bar=None, more=None) -> None:
    """The jobs on a process pool.  Interrupted (Ctrl-C) or failing, the pool is ended at once:
    queued jobs cancelled, running workers terminated (:func:`_end_pool`); every job that had
    finished is already in the cache, so a rerun resumes from there.  ``more(i)``: the indices of
    jobs (appended to ``jobs``) to submit once job ``i`` has finished (:func:`run_jobs_then`)."""
    counter = multiprocessing.Value("q", 0) if units_bar is not None else None
    size = workers if more is not None else min(workers, len(todo))
    pool = ProcessPoolExecutor(max_workers=size, initializer=_worker_init, initargs=(counter,))
    try:
        pending = {pool.submit(_call, jobs[i]): i for i in todo}
        while pending:
            done, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for f in done:
                i = pending.pop(f)
                finish(i, f.result())
                for j in (more(i) if more is not None else ()):
                    pending[pool.submit(_call, jobs[j])] = j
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
    return _run_all(list(jobs), folder, workers, progress, desc, backend, unit, ray_address, times, None)[0]


def run_jobs_then(jobs: list[Job], then: Callable[[int, dict], list[Job]], folder: str | Path | None = None,
                  workers: int = 2, progress: bool = True, desc: str = "jobs", backend: str = "process",
                  ray_address: str | None = None, times: list[JobTime] | None = None
                  ) -> tuple[list[dict], list[list[dict]]]:
    """:func:`run_jobs` of ``jobs`` and of the follow-up jobs ``then(i, result)`` returns for each, in one pool.

    ``then`` is called in this process as soon as job ``i`` has finished (or was read from the cache), e.g. to
    write the files its follow-ups read; they start as soon as a worker is free, not after the slowest of
    ``jobs``.  Returns the results of ``jobs`` and, for each, its follow-ups' in their order; ``times`` gets
    the JobTimes of ``jobs``, then each job's follow-ups' in turn.  The results are those of two
    :func:`run_jobs` calls (every job seeds itself); on Ray the two stages run one after the other.
    """
    jobs = list(jobs)
    if backend == "ray":
        t1, t2 = [], []
        first = run_jobs(jobs, folder, workers, progress, desc, backend, ray_address=ray_address, times=t1)
        follow = [then(i, r) for i, r in enumerate(first)]
        flat = run_jobs([j for js in follow for j in js], folder, workers, progress, desc, backend,
                        ray_address=ray_address, times=t2)
        if times is not None:
            times += t1 + t2
        ends = list(itertools.accumulate(len(js) for js in follow))
        return first, [flat[e - len(js):e] for js, e in zip(follow, ends)]
    n = len(jobs)
    flat_times: list[JobTime] = []
    results, of = _run_all(jobs, folder, workers, progress, desc, backend, "units", ray_address, flat_times, then)
    if times is not None:
        times += flat_times[:n] + [flat_times[j] for i in range(n) for j in of[i]]
    return results[:n], [[results[j] for j in of[i]] for i in range(n)]


def _run_all(jobs: list[Job], folder, workers: int, progress: bool, desc: str, backend: str, unit: str,
             ray_address, times: list[JobTime] | None, then) -> tuple[list[dict], dict[int, list[int]]]:
    """The engine of :func:`run_jobs` and :func:`run_jobs_then`: ``jobs`` grows by the follow-ups of
    ``then`` (not on Ray); returns every result and, per first job, the indices of its follow-ups."""
    global _PROGRESS
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if ray_address and backend != "ray":
        raise InputError(f"--ray-address {ray_address}: needs --backend ray")
    n_first = len(jobs)
    results: list[dict | None] = [None] * len(jobs)
    cache = Path(folder) / "jobs" if folder is not None else None

    paths: dict[int, Path] = {}  # job -> its cache file (its key hashes every file it names: once per job)

    def cached(i: int) -> bool:
        if cache is not None:
            paths[i] = cache / f"{job_key(jobs[i])}.npz"
            if paths[i].exists():
                results[i] = _load(paths[i])
        return results[i] is not None

    todo = [i for i in range(len(jobs)) if not cached(i)]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc=desc, disable=not progress, leave=False)
    units = sum(jobs[i].units for i in todo)
    units_bar = (tqdm(total=units, desc=f"{desc} ({unit})", unit=unit[:-1] if unit.endswith("s") else unit,
                      leave=False, position=1)
                 if progress and units else None)  # (follow-ups' units count only on a bar the first jobs made)

    seconds: dict[int, list] = {}
    follow: dict[int, list[int]] = {}

    def finish(i: int, res: dict) -> None:
        seconds[i] = res.pop(_SECONDS, [0.0, 0.0])
        results[i] = res
        if cache is not None:
            _save(paths[i], res)
        bar.update(1)

    def more(i: int) -> list[int]:
        """Job ``i``'s follow-ups appended to ``jobs``: those not in the cache, to run."""
        if then is None or i >= n_first:
            return []
        new = then(i, results[i])
        follow[i] = list(range(len(jobs), len(jobs) + len(new)))
        jobs.extend(new)
        results.extend([None] * len(new))
        run = [j for j in follow[i] if not cached(j)]
        bar.total += len(new)
        bar.update(len(new) - len(run))
        if units_bar is not None:
            units_bar.total += sum(jobs[j].units for j in run)
            units_bar.refresh()
        return run

    todo += [j for i in range(n_first) if i not in todo for j in more(i)]  # follow-ups of cached jobs
    if backend == "ray" and todo:
        _run_ray(jobs, todo, workers, finish, cache, units_bar, ray_address)
    elif todo and (workers == 1 or (len(todo) == 1 and then is None)):
        _PROGRESS = None if units_bar is None else units_bar.update
        try:
            with single_threaded_blas():
                queue = deque(todo)
                while queue:
                    i = queue.popleft()
                    finish(i, _call(jobs[i]))
                    queue.extend(more(i))
        finally:
            _PROGRESS = None
    elif todo:
        _run_process(jobs, todo, workers, finish, units_bar, more if then is not None else None)
    if units_bar is not None:
        units_bar.close()
    bar.close()
    if times is not None:
        times += [JobTime(job.label, *map(float, seconds.get(i, [0.0, 0.0])), i not in seconds)
                  for i, job in enumerate(jobs)]
    return results, follow  # type: ignore[return-value]
