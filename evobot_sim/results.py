"""What every study writes: 95 % intervals, package versions, CSVs of exactly what is plotted, figures, summaries.

Shared by the 2D study (:mod:`evobot_sim.paper2d`) and the robot studies
(:mod:`evobot_sim.studies`); every file goes through :mod:`agents.io.atomic`.
"""

from __future__ import annotations

import csv
import io
import platform
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from agents.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

__all__ = ["Blob", "Json", "Plot", "Table", "mean_ci95", "paired_auc", "welch_ci95", "welch_half_width", "t95", "versions", "write_csv",
           "write_figure", "write_files", "write_plot", "write_summary"]

# two-sided 95% Student-t critical values for n-1 degrees of freedom (n = 2..30), else normal
_T95 = [12.71, 4.30, 3.18, 2.78, 2.57, 2.45, 2.36, 2.31, 2.26, 2.23, 2.20, 2.18, 2.16, 2.14, 2.13, 2.12, 2.11, 2.10,
        2.09, 2.09, 2.08, 2.07, 2.07, 2.06, 2.06, 2.06, 2.05, 2.05, 2.05]


def mean_ci95(x: np.ndarray) -> tuple[float, float]:
    """Mean and half-width of its 95% confidence interval (Student t) over the runs in ``x``."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n < 2:
        return (float(x.mean()) if n else float("nan")), float("nan")
    return float(x.mean()), float(t95(n) * x.std(ddof=1) / np.sqrt(n))


def t95(n: int) -> float:
    """The two-sided 95 % Student-t critical value for the mean of ``n`` runs (n − 1 degrees of freedom)."""
    return _T95[n - 2] if n - 2 < len(_T95) else 1.96


def versions() -> dict:
    out = {"python": platform.python_version()}
    for pkg in ("evobot-sim", "numpy", "gymnasium", "pybullet", "filterpy", "yourdfpy", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def welch_ci95(xa: np.ndarray, xb: np.ndarray) -> float:
    """Half-width of the 95 % Welch t interval of mean(xa) - mean(xb) (independent samples; NaN if n < 2)."""
    xa, xb = np.asarray(xa, float), np.asarray(xb, float)
    if len(xa) > 1 and len(xb) > 1:
        return welch_half_width(xa.var(ddof=1) / len(xa), len(xa), xb.var(ddof=1) / len(xb), len(xb))
    return float("nan")


def welch_half_width(va: float, na: int, vb: float, nb: float) -> float:
    """The 95 % Welch t half-width from the variances of the two means (va = s_a²/n_a) and the run counts."""
    df = (va + vb) ** 2 / max(va**2 / (na - 1) + vb**2 / (nb - 1), 1e-300)
    t = _T95[min(int(df), len(_T95)) - 1] if df >= 1 and int(df) - 1 < len(_T95) else 1.96
    return float(t * np.sqrt(va + vb))


def paired_auc(a: np.ndarray, b: np.ndarray) -> dict:
    """Area under the evaluation curve (mean over episodes) per run, for two (runs, episodes) arrays.

    Returns the mean AUC of each, their difference ``a - b`` with a 95% CI (Welch-style
    t interval on independent runs: the two strategies' runs are not paired), and the
    run counts.
    """
    xa, xb = np.nanmean(a, axis=1), np.nanmean(b, axis=1)
    xa, xb = xa[np.isfinite(xa)], xb[np.isfinite(xb)]
    ma, ha = mean_ci95(xa)
    mb, hb = mean_ci95(xb)
    hw = welch_ci95(xa, xb)
    return {"auc_a": round(ma, 3), "ci95_a": round(ha, 3), "auc_b": round(mb, 3), "ci95_b": round(hb, 3),
            "diff": round(ma - mb, 3), "diff_ci95": round(hw, 3), "n_a": int(len(xa)), "n_b": int(len(xb))}


def write_figure(out: Path, name: str, fig, header: list[str], rows, summary: dict) -> dict:
    """``<name>.png``, ``<name>.csv`` (exactly the plotted data) and ``<name>.json`` (the summary)."""
    from evobot_sim import plots  # lazy: matplotlib, which the caller that made ``fig`` already loaded

    out.mkdir(parents=True, exist_ok=True)
    plots.save(fig, out / f"{name}.png")
    write_csv(out / f"{name}.csv", header, rows)
    summary = {"figure": name, **summary, "versions": versions(),
               "files": [f"{name}.png", f"{name}.csv", f"{name}.json"]}
    atomic_write_json(out / f"{name}.json", summary)
    return summary


def write_plot(fig, png: Path, *tables: tuple[Path, list[str], list]) -> Path:
    """A figure as ``png`` and, after it, each ``(csv path, header, rows)`` of exactly what it plots."""
    from evobot_sim import plots  # lazy: matplotlib, which the caller that made ``fig`` already loaded

    plots.save(fig, png)
    for path, header, rows in tables:
        write_csv(path, header, rows)
    return Path(png)


@dataclass(frozen=True)
class Table:
    """A CSV to write (:func:`write_files`): exactly what a figure plots, or a table of its own."""

    path: Path
    header: list
    rows: list


@dataclass(frozen=True)
class Plot:
    """A figure to write as ``png``, then the :class:`Table` of exactly what it plots (:func:`write_files`)."""

    fig: object
    png: Path
    tables: tuple = ()


@dataclass(frozen=True)
class Json:
    """A JSON document to write (:func:`write_files`), e.g. a check's result."""

    path: Path
    data: dict


@dataclass(frozen=True)
class Blob:
    """Bytes to write as they are (:func:`write_files`): a video, a PNG frame."""

    path: Path
    data: bytes


def write_files(files) -> list[Path]:
    """A report's files in order, each atomically and into its folder (made if missing): a :class:`Plot` as its
    PNG, then its CSVs (:func:`write_plot`); a :class:`Table` as a CSV; a :class:`Json`; a :class:`Blob`.  Returns
    every path written."""
    paths = []
    for f in files:
        for p in ([f.png, *(t.path for t in f.tables)] if isinstance(f, Plot) else [f.path]):
            Path(p).parent.mkdir(parents=True, exist_ok=True)
            paths.append(Path(p))
        if isinstance(f, Plot):
            write_plot(f.fig, f.png, *((t.path, t.header, t.rows) for t in f.tables))
        elif isinstance(f, Table):
            write_csv(f.path, f.header, f.rows)
        elif isinstance(f, Json):
            atomic_write_json(f.path, f.data)
        else:
            atomic_write_bytes(f.path, f.data)
    return paths


def write_csv(path: Path, header: list[str], rows) -> None:
    """A CSV of exactly the plotted data: floats at full precision (``repr``, round-trips bit for bit), atomically."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


_COMMAND: list[str] = []  # the command line of this process's `evobot-sim` call (cli.main records it)


def record_command(argv: list[str]) -> None:
    """Remember the command line, for every summary this process writes (and its report.html)."""
    _COMMAND[:] = ["evobot-sim", *map(str, argv)]


def command_line() -> list[str] | None:
    return list(_COMMAND) or None


def write_summary(out: Path, summary: dict) -> None:
    """``out/summary.json``, atomically, with the command line that made it when there was one."""
    if command_line() and "command" not in summary:
        summary = {"command": command_line(), **summary}
    atomic_write_json(out / "summary.json", summary)
