"""One BLAS thread in this process and the children it starts (the runner's workers, a local Ray).

A threaded matrix product can differ from a single-threaded one in the last bit, so every job
of :mod:`evobot_sim.runner` runs with one BLAS thread: its results do not depend on where it
ran.  The count is set through the C API of every OpenBLAS found in ``/proc/self/maps``
(numpy's and scipy's bundled copies, by their symbol names) and in the environment variables
children read; elsewhere only the variables are set.
"""

from __future__ import annotations

import contextlib
import ctypes
import os

__all__ = ["one_blas_thread", "single_threaded_blas"]

_BLAS_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
                 "openblas_set_num_threads")


def _blas_libs() -> list:
    """(get, set) thread-count functions of every OpenBLAS loaded in this process (Linux; else [])."""
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower() and ln.split()[-1].startswith("/")})
    except OSError:
        return []
    out = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SETTERS:
            setter = getattr(lib, name, None)
            getter = getattr(lib, name.replace("set_", "get_"), None)
            if setter is not None and getter is not None:
                setter.argtypes, getter.restype = [ctypes.c_int], ctypes.c_int
                out.append((getter, setter))
                break
    return out


def one_blas_thread() -> None:
    """Set every OpenBLAS loaded in this process to one thread (a pool worker, as it starts)."""
    for _, set_ in _blas_libs():
        set_(1)


@contextlib.contextmanager
def single_threaded_blas():
    """Run the block with one BLAS thread (restored afterwards); children started inside inherit it.

    A threaded matrix product can differ from a single-threaded one in the last bit; one
    thread everywhere makes results independent of where a job runs.
    """
    keys = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    old_env = {k: os.environ.get(k) for k in keys}
    for k in keys:
        os.environ[k] = "1"
    libs = _blas_libs()
    old = [get() for get, _ in libs]
    for _, set_ in libs:
        set_(1)
    try:
        yield
    finally:
        for (_, set_), n in zip(libs, old):
            set_(n)
        for k, v in old_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
