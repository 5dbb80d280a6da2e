"""Ctrl-C during run_jobs on the process pool: the workers are ended at once (not after the
jobs in flight finish) and the jobs that had finished stay cached for the rerun."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

JOBS = '''
import os, time
from pathlib import Path

def quick(i, folder):
    return {"i": i}

def slow(i, folder):
    Path(folder, f"running_{os.getpid()}").write_text("")
    time.sleep(300)  # far longer than the test waits: a pool that waits for it fails the test
    return {"i": i}
'''

DRIVER = '''
import multiprocessing, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # a background parent may have ignored it
sys.path.insert(0, sys.argv[2])
from slowjobs import quick, slow
from evobot_sim.runner import Job, run_jobs

f = sys.argv[1]
try:
    run_jobs([Job(slow, {"i": 0, "folder": f}), Job(quick, {"i": 1, "folder": f}), Job(slow, {"i": 2, "folder": f}),
              Job(slow, {"i": 3, "folder": f})], f, workers=2, progress=False)
except KeyboardInterrupt:
    print("interrupted; live children:", len(multiprocessing.active_children()), flush=True)
    sys.exit(130)
'''


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state != "Z"


def _wait_for(cond, limit_s: float = 120.0) -> None:
    end = time.monotonic() + limit_s
    while not cond():
        assert time.monotonic() < end, "the condition never came true"
        time.sleep(0.05)


def test_ctrl_c_ends_the_workers_and_keeps_the_finished_jobs(tmp_path):
    (tmp_path / "slowjobs.py").write_text(textwrap.dedent(JOBS))
    folder = tmp_path / "cache"
    folder.mkdir()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", DRIVER, str(folder), str(tmp_path)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the quick job is cached and both workers are inside slow jobs
        _wait_for(lambda: len(list((folder / "jobs").glob("*.npz"))) == 1 if (folder / "jobs").exists() else False)
        _wait_for(lambda: len(list(folder.glob("running_*"))) == 2)
        workers = [int(p.name.split("_")[1]) for p in folder.glob("running_*")]
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)  # the slow jobs would take 300 s
    finally:
        if proc.poll() is None:
            proc.kill()
        for p in folder.glob("running_*"):  # a failed test leaves no sleeping worker behind
            try:
                os.kill(int(p.name.split("_")[1]), signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert proc.returncode == 130, err
    assert "interrupted; live children: 0" in out
    assert not any(_alive(pid) for pid in workers)
    assert len(list((folder / "jobs").glob("*.npz"))) == 1  # the finished job, kept for the rerun


def _sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def test_end_pool_returns_only_after_every_worker_is_reaped():
    """The executor's manager thread joins the workers too; _end_pool returns after it has, so no
    dead worker is still counted as a live child (the race that made the Ctrl-C test flaky)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from evobot_sim.runner import _end_pool

    pool = ProcessPoolExecutor(max_workers=2)
    for _ in range(3):
        pool.submit(_sleep, 300.0)
    _wait_for(lambda: len(pool._processes) == 2 and all(p.is_alive() for p in pool._processes.values()))
    time.sleep(0.5)  # both workers are inside a job
    procs = list(pool._processes.values())
    manager = pool._executor_manager_thread
    _end_pool(pool)
    assert not manager.is_alive()
    assert all(p.exitcode is not None for p in procs)
    assert not any(p in multiprocessing.active_children() for p in procs)
