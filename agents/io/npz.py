"""Opening a project ``.npz`` file for reading, with every problem as one line naming the file; writing one as bytes.

The knowledge base (:mod:`agents.som.knowledge_base`) and the successor-features file
(:mod:`agents.sf.sf_file`) read their files the same way: leftovers of killed
atomic saves are removed, the path must be a regular readable file that starts as a zip
archive (or a ``.npy``, refused by name), and ``np.load`` must give a zip archive without
pickles.  Any other file is "not a <kind> file" (never advice to load it with pickles).  Their own keys and values are checked by their loaders.

:func:`npz_bytes` is the other direction: the bytes ``np.savez`` writes, to be written atomically
(:func:`agents.io.atomic.atomic_write_bytes`) or hashed before they are.
"""

from __future__ import annotations

import io
import os
import stat
from pathlib import Path
from collections.abc import Callable
from typing import NoReturn

import numpy as np

from agents.io.atomic import remove_stale_temps

__all__ = ["file_magic", "file_problem", "npz_bytes", "one_line", "open_npz", "read_npz"]

def npz_bytes(**arrays) -> bytes:
    """The ``.npz`` file ``np.savez(path, **arrays)`` would write, as bytes."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip's first member, an empty zip
_NPY_MAGIC = b"\x93NUMPY"


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (its type name if it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def file_problem(path: str | os.PathLike) -> str | None:
    """Why ``path`` cannot be read as a regular file ("no such file", "is a folder, ..."), or None."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return "no such file"
    except (OSError, ValueError) as exc:  # a symlink loop, a name too long, no permission, a NUL byte
        return f"cannot access: {getattr(exc, 'strerror', None) or one_line(exc)}"
    if stat.S_ISDIR(st.st_mode):
        return "is a folder, not a regular file"
    if not stat.S_ISREG(st.st_mode):
        return "not a regular file"
    return None


def file_magic(path: str | os.PathLike) -> str | None:
    """What a file's first bytes say it is: "zip" (an ``.npz``), "npy", "empty", or None
    (anything else: text, CSV, a pickle...).  ``OSError`` if it cannot be read."""
    with open(path, "rb") as fh:
        head = fh.read(len(_NPY_MAGIC))
    if not head:
        return "empty"
    if head.startswith(_ZIP_MAGIC):
        return "zip"
    return "npy" if head.startswith(_NPY_MAGIC) else None


def open_npz(path: Path, fail: Callable[[str], NoReturn], kind: str) -> np.lib.npyio.NpzFile:
    """``np.load(path)`` of a ``kind`` file (e.g. "knowledge-base"); any problem goes to ``fail(one line)``."""
    remove_stale_temps(path)  # best effort: what killed saves of this path left behind
    why = file_problem(path)
    if why:
        fail(why)
    try:
        magic = file_magic(path)
    except PermissionError as exc:
        fail(f"cannot read: {exc.strerror}")
    except OSError as exc:
        fail(f"cannot read: {getattr(exc, 'strerror', None) or one_line(exc)}")
    if magic == "empty":
        fail(f"is empty, not a {kind} file")
    if magic is None:  # np.load would try a pickle and suggest allow_pickle: it is simply some other file
        fail(f"not a {kind} file (a {kind} file is an .npz archive; this is neither .npz nor .npy)")
    try:
        z = np.load(path, allow_pickle=False)
    except PermissionError as exc:
        fail(f"cannot read: {exc.strerror}")
    except Exception as exc:  # a truncated or damaged archive / .npy, a pickled .npy
        fail(f"not a readable {kind} .npz (truncated or corrupt?): {one_line(exc)}")
    if not isinstance(z, np.lib.npyio.NpzFile):
        if isinstance(z, np.ndarray):
            fail(f"is a plain .npy array, not a {kind} .npz")
        fail(f"not a {kind} .npz (np.load gave a {type(z).__name__})")
    return z


def read_npz(path: Path, fail: Callable[[str], NoReturn], kind: str, keys: tuple[str, ...],
             optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Every entry of ``keys`` (all required) and of ``optional`` (where present) of a ``kind`` file, as arrays.

    A missing required key, an entry that cannot be read (truncated, bad CRC, an object
    array, an absurd header) or one that is not a ``.npy`` array goes to ``fail(one line)``.
    """
    z = open_npz(path, fail, kind)
    d = {}
    try:
        missing = [k for k in keys if k not in z.files]
        if missing:
            fail(f"missing key(s) {', '.join(missing)} (not a {kind} file?)")
        for k in keys + tuple(k for k in optional if k in z.files):
            try:
                d[k] = z[k]
            except Exception as exc:  # truncated / bad CRC / object array / absurd header (MemoryError)
                fail(f"entry {k!r} cannot be read (truncated or corrupt file?): {one_line(exc)}")
            if not isinstance(d[k], np.ndarray):
                fail(f"entry {k!r} is not a .npy array")
    finally:
        z.close()
    return d
