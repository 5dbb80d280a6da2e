"""Arena check: how much of a layout's free floor counts as "close"?

Karimpanal & Bouffanais, Sec. 4.2: the robot is penalised (-100) and its non-safe actions
are gated whenever any of its three IR sensors (72 deg apart) reads an obstacle within
30 cm (:mod:`evobot_sim.robot.gating`).  In a cluttered 1.8 m arena much of the free space can
be "close"; the layout then decides whether there is room to learn anything.  This
module measures it with the real parts:

1. poses ``(x, y, yaw)`` are drawn uniformly over the floor inside the border walls
   (``Layout.free_lo`` .. ``free_hi``) and uniformly in yaw;
2. a pose is *collision-free* when the robot's footprint disc (URDF, the env's own test
   :meth:`evobot_sim.robot.world.World.footprint_clear`) keeps ``clearance`` from every wall and
   box; the others are dropped;
3. the settled robot is teleported there in a PyBullet DIRECT :class:`~evobot_sim.robot.world.World`
   (``resetBasePositionAndOrientation``, no physics step) and the three IR rays are cast
   from the sensor frames (:meth:`evobot_sim.robot.sensors.IRSensors.true_distances`);
4. the distances go through the sensor's range model (:class:`evobot_sim.robot.sensors.IRModel`)
   once noise-free (``sigma_x = 0``: saturation and 12-bit quantisation only) and once
   with its fitted Gaussian noise, and the gating rule (:func:`evobot_sim.robot.gating.safe_mask`)
   is applied to both readings.

Shares are over the collision-free poses.  Under the paper's table every "close"
combination leaves fewer than 5 safe actions, so ``gated_share`` equals ``close_share``
(both are reported, so a change of the table shows); ``mean_safe_actions`` says how many
actions are left on average.  ``start_share`` is the share the env's start sampler would
accept (footprint 2 cm clear and every exact ray distance > 0.33 m,
:meth:`~evobot_sim.robot.world.World.random_free_pose`).  ``grid_close`` is the close share per
square cell of ``cell_m`` (NaN where no collision-free pose fell), for a map.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from arena.layout import Layout, available_layouts, load_layout

from evobot_sim.errors import InputError
from evobot_sim.results import Json, Plot, Table, write_files
from evobot_sim.robot.gating import CLOSE_RANGE_M, safe_mask
from evobot_sim.robot.world import World, resolve_layout

__all__ = ["ArenaCheck", "arena_report_files", "close_share", "read_pose", "robot_layouts", "write_arena_report"]

_COMBO = ("L", "C", "R")


@dataclass(frozen=True)
class ArenaCheck:
    """Result of :func:`close_share` for one layout (shares over the collision-free poses)."""

    layout: str  #: the layout's source, e.g. ``arena/evobot.toml``
    n_sampled: int  #: poses drawn over the floor
    n_free: int  #: of which collision-free
    close_share: float  #: noise-free reading has a range <= 0.30 m
    close_share_noisy: float  #: the same with the fitted IR noise
    gated_share: float  #: noise-free: fewer than all 5 actions are safe
    mean_safe_actions: float  #: noise-free: mean size of the safe set (5 when not close)
    start_share: float  #: the env's start sampler would accept the pose
    combo_shares: dict  #: share of each close combination, e.g. ``"L.."``, ``"LCR"``
    seed: int
    clearance_m: float
    cell_m: float
    grid_close: np.ndarray = field(repr=False)  #: (ny, nx) close share per cell, NaN if empty
    grid_count: np.ndarray = field(repr=False)  #: (ny, nx) collision-free poses per cell
    arena: Layout | None = field(default=None, repr=False, compare=False)  #: the layout itself, for maps

    def to_dict(self) -> dict:
        """JSON-able summary (the grid as nested lists, NaN as ``None``)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "arena"}
        d["grid_close"] = [[None if not np.isfinite(v) else round(float(v), 4) for v in row]
                           for row in self.grid_close]
        d["grid_count"] = self.grid_count.tolist()
        return d

    def summary(self) -> dict:
        """For a summary.json: the numbers and the printable line, no maps."""
        out = {k: v for k, v in self.to_dict().items() if k not in ("grid_close", "grid_count")}
        out["line"] = self.line()
        return out

    def line(self) -> str:
        """One printable line."""
        return (f"{self.layout}: close {100 * self.close_share:.1f} % of {self.n_free} collision-free poses "
                f"(with IR noise {100 * self.close_share_noisy:.1f} %), gated {100 * self.gated_share:.1f} %, "
                f"mean safe actions {self.mean_safe_actions:.2f}/5, start-eligible {100 * self.start_share:.1f} %")


def robot_layouts() -> list[str]:
    """Names of the packaged layouts the robot can use (metres, square): ``evobot``, ``evobot_open``."""
    out = []
    for name in available_layouts():
        L = load_layout(name)
        if L.units == "m" and L.width == L.height:
            out.append(name)
    return out


def read_pose(world: World, pose, rng: np.random.Generator | None = None) -> dict:
    """Teleport the robot to ``pose`` and read its IR sensors (no physics step).

    Parameters
    ----------
    world : World
    pose : (x, y, yaw)
    rng : numpy.random.Generator, optional
        Noise source; ``None`` for the noise-free reading (range model with ``sigma_x = 0``).

    Returns
    -------
    dict
        ``true`` exact distances (L, C, R; inf = no hit), ``ranges`` reported ranges,
        ``close`` (any <= 0.30 m), ``n_safe`` safe actions under the gating table.
    """
    world._teleport(pose)
    d = world.ir.true_distances()
    model = world.ir.model if rng is not None else dataclasses.replace(world.ir.model, sigma_x=0.0)
    ranges, _ = model.measure(d, rng if rng is not None else np.random.default_rng(0))
    return {"true": d, "ranges": ranges, "close": bool((ranges <= CLOSE_RANGE_M).any()),
            "n_safe": int(safe_mask(ranges).sum())}


def close_share(layout: str | Layout, n_poses: int = 20_000, seed: int = 0, clearance: float = 0.0,
                cell_m: float = 0.1, world: World | None = None, progress: bool = False) -> ArenaCheck:
    """Share of collision-free poses of ``layout`` whose IR reading is "close" (module docstring).

    Parameters
    ----------
    layout : str or Layout
        Layout name or path (metres, square).
    n_poses : int
        Poses drawn uniformly over the floor (before dropping the colliding ones).
    seed : int
        Seeds the poses (``default_rng([seed, 0])``) and the IR noise (``[seed, 1]``).
    clearance : float
        Minimum gap (m) between the footprint disc and any wall or box (0: touching is free).
    cell_m : float
        Cell size of the coarse map (m).
    world : World, optional
        Reuse an existing world of this layout (else one is made and closed).
    progress : bool
        tqdm bar over the poses.

    Returns
    -------
    ArenaCheck
    """
    if int(n_poses) != n_poses or n_poses < 1:
        raise ValueError(f"n_poses must be a positive integer, got {n_poses}")
    if not cell_m > 0:
        raise ValueError(f"cell_m must be positive, got {cell_m}")
    L = resolve_layout(layout)
    own = world is None
    w = World(L) if own else world
    try:
        rng = np.random.default_rng([seed, 0])
        noise = np.random.default_rng([seed, 1])
        xy = rng.uniform(L.free_lo, L.free_hi, size=(int(n_poses), 2))
        yaw = rng.uniform(-math.pi, math.pi, size=int(n_poses))
        nx, ny = math.ceil(L.width / cell_m - 1e-9), math.ceil(L.height / cell_m - 1e-9)
        count, n_close = np.zeros((ny, nx), np.int64), np.zeros((ny, nx), np.int64)
        close, close_noisy, n_safe, start_ok, combos = [], [], [], [], {}
        for (x, y), th in tqdm(zip(xy, yaw), total=len(yaw), desc=f"arena check {L.source}",
                               disable=not progress, leave=False):
            if not w.footprint_clear((x, y), clearance):
                continue
            r = read_pose(w, (x, y, th))
            noisy, _ = w.ir.model.measure(r["true"], noise)
            close.append(r["close"])
            close_noisy.append(bool((noisy <= CLOSE_RANGE_M).any()))
            n_safe.append(r["n_safe"])
            start_ok.append(w.footprint_clear((x, y), 0.02) and r["true"].min() > CLOSE_RANGE_M + 0.03)
            key = "".join(c if v else "." for c, v in zip(_COMBO, r["ranges"] <= CLOSE_RANGE_M))
            combos[key] = combos.get(key, 0) + 1
            i, j = min(int(y // cell_m), ny - 1), min(int(x // cell_m), nx - 1)
            count[i, j] += 1
            n_close[i, j] += r["close"]
    finally:
        if own:
            w.close()
    n = len(close)
    if n == 0:
        raise InputError(f"{L.source}: none of {n_poses} poses is collision-free")
    with np.errstate(invalid="ignore", divide="ignore"):
        grid = np.where(count > 0, n_close / np.maximum(count, 1), np.nan)
    n_safe = np.asarray(n_safe)
    return ArenaCheck(
        layout=L.source, n_sampled=int(n_poses), n_free=n, close_share=float(np.mean(close)),
        close_share_noisy=float(np.mean(close_noisy)), gated_share=float(np.mean(n_safe < 5)),
        mean_safe_actions=float(n_safe.mean()), start_share=float(np.mean(start_ok)),
        combo_shares={k: round(v / n, 5) for k, v in sorted(combos.items())}, seed=int(seed),
        clearance_m=float(clearance), cell_m=float(cell_m), grid_close=grid, grid_count=count, arena=L)


def write_arena_report(checks: list[ArenaCheck], out: str | Path, min_count: int = 10) -> list[Path]:
    """:func:`arena_report_files`, written; their paths."""
    return write_files(arena_report_files(checks, out, min_count))


def arena_report_files(checks: list[ArenaCheck], out: str | Path, min_count: int = 10) -> list:
    """``arena_check.png`` (one close-share map per layout), ``arena_check.csv`` (its cells), ``arena_check.json``,
    to write (:func:`evobot_sim.results.write_files`).

    Cells with fewer than ``min_count`` collision-free poses (e.g. the slivers along the
    walls) are left blank in the map; the CSV has every cell and a ``plotted`` column.
    """
    from evobot_sim import plots  # matplotlib: when a map is drawn (evobot_sim.commands)

    out = Path(out)
    fig, axes = plots.plt.subplots(1, len(checks), figsize=(4.2 * len(checks), 3.8), squeeze=False)
    rows = []
    for ax, c in zip(axes[0], checks):
        L = c.arena if c.arena is not None else load_layout(c.layout)
        ny, nx = c.grid_close.shape
        shown = np.where(c.grid_count >= min_count, c.grid_close, np.nan)
        im = ax.imshow(shown, origin="lower", extent=(0, nx * c.cell_m, 0, ny * c.cell_m),
                       vmin=0, vmax=1, cmap="magma_r", interpolation="nearest")
        for b in L.obstacles:
            ax.add_patch(plots.plt.Rectangle(np.asarray(b.center) - np.asarray(b.size) / 2, *b.size,
                                             fill=False, ec="tab:cyan", lw=1.5))
        for g in L.goals:
            ax.add_patch(plots.plt.Circle(g.center, g.radius, fill=False, ls="--", color="tab:green"))
            ax.annotate(g.name, g.center, ha="center", va="center", fontsize=7, color="tab:green")
        ax.set_xlim(0, L.width), ax.set_ylim(0, L.height), ax.set_aspect("equal")
        ax.set_title(f"{Path(c.layout).stem}: close {100 * c.close_share:.0f} % of free poses", fontsize=9)
        ax.set_xlabel("x (m)")
        for i in range(ny):
            for j in range(nx):
                v = c.grid_close[i, j]
                rows.append([c.layout, float(j * c.cell_m), float(i * c.cell_m), c.cell_m,
                             int(c.grid_count[i, j]), "" if not np.isfinite(v) else float(v),
                             bool(np.isfinite(shown[i, j]))])
    axes[0, 0].set_ylabel("y (m)")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="share of poses reading 'close' (<= 0.30 m)")
    header = ["layout", "x_lo", "y_lo", "cell_m", "n_poses", "close_share", "plotted"]
    return [Plot(fig, out / "arena_check.png", (Table(out / "arena_check.csv", header, rows),)),
            Json(out / "arena_check.json", {"check": "arena", "close_range_m": CLOSE_RANGE_M,
                                            "map_min_count": min_count, "layouts": [c.to_dict() for c in checks]})]
