"""The fitted EvoBot parameters: ``evobot_sim/params/evobot.json``, loaded and validated.

The file is written by ``evobot-sim calibrate LOGDIR`` (:func:`evobot_sim.calibration.fits.calibrate`)
from real EvoBot sensor logs; its ``sim`` section holds the numbers the simulator uses
(each with the path of the fit it comes from), ``fits`` every fitted number with its
unit, method and source files, ``provenance`` the source folder, files (SHA-256), the
logs' source commits, the fit date and the command.  :func:`load_params` reads the
packaged file through :mod:`importlib.resources` (cached) or any other path; a
malformed file raises :class:`CalibrationError` with one line
``"<file>: <problem>"``.  :data:`SCHEMA` and :data:`SIM_KEYS` are the document's contract
with its writer, :mod:`evobot_sim.calibration` (which imports them from here).
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path


class CalibrationError(ValueError):
    """A log or a parameters file that cannot be used; message ``"<file>: <problem>"``."""


#: parameters the simulator uses: name -> (path in ``fits``, unit)
SIM_KEYS = {
    "ir_sigma_x": ("ir.sigma_x", "ADC fraction"),
    "odom_frac": ("encoder.straight.sigma_frac_step", "fraction of a track's travel per control step"),
    "yaw_sigma_deg": ("imu.yaw_sigma_moving_deg", "deg"),
    "yaw_drift_deg_per_min": ("imu.yaw_drift_deg_per_min", "deg/min"),
    "flow_scale": ("flow.scale", "1"),
    "flow_scale_spread": ("flow.scale_spread", "1"),
    "flow_frac": ("flow.sigma_frac_step", "fraction of the travel per control step"),
}
SCHEMA = "evobot-sim/params/1"

#: valid range of every ``sim`` value (inclusive)
_RANGES = {
    "ir_sigma_x": (0.0, 0.1), "odom_frac": (0.0, 0.5), "yaw_sigma_deg": (0.0, 10.0),
    "yaw_drift_deg_per_min": (0.0, 30.0), "flow_scale": (0.1, 10.0), "flow_scale_spread": (0.0, 1.0),
    "flow_frac": (0.0, 1.0), "control_dt_s": (1e-3, 10.0),
}


@dataclass(frozen=True)
class FittedParams:
    """The ``sim`` numbers of a parameters file (units in the field comments)."""

    path: str
    ir_sigma_x: float  #: IR noise, ADC fraction of 3.3 V
    odom_frac: float  #: per-track odometry sigma, fraction of the travel per control step
    yaw_sigma_deg: float  #: IMU yaw white noise while driving (deg)
    yaw_drift_deg_per_min: float  #: IMU yaw drift rate (deg/min)
    flow_scale: float  #: optical-flow distance / encoder distance
    flow_scale_spread: float  #: relative robot-to-robot spread of flow_scale
    flow_frac: float  #: optical-flow sigma, fraction of the travel per control step
    control_dt_s: float  #: control step the per-step fractions refer to (s)
    document: dict  #: the whole file

    @property
    def yaw_sigma_rad(self) -> float:
        return math.radians(self.yaw_sigma_deg)

    @property
    def yaw_drift_rad_per_s(self) -> float:
        return math.radians(self.yaw_drift_deg_per_min) / 60.0


def default_params_path() -> Path:
    res = importlib.resources.files("evobot_sim") / "params" / "evobot.json"
    return Path(str(res))


def validate(doc, path) -> FittedParams:
    """Check a parameters document; :class:`CalibrationError` naming ``path`` if not usable."""
    def fail(problem):
        return CalibrationError(f"{path}: {problem}")

    if not isinstance(doc, dict):
        raise fail("not a JSON object")
    if doc.get("schema") != SCHEMA:
        raise fail(f"schema is {doc.get('schema')!r}, expected {SCHEMA!r}")
    for key in ("provenance", "sim", "fits"):
        if not isinstance(doc.get(key), dict):
            raise fail(f"missing section {key!r}")
    prov = doc["provenance"]
    for key in ("source_folder", "files", "fit_date", "commits"):
        if key not in prov:
            raise fail(f"provenance lacks {key!r}")
    values = {}
    for name in (*SIM_KEYS, "control_dt_s"):
        entry = doc["sim"].get(name)
        v = entry.get("value") if isinstance(entry, dict) else None
        lo, hi = _RANGES[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise fail(f"sim.{name}.value must be a number in [{lo:g}, {hi:g}], got {v!r}")
        values[name] = float(v)
    return FittedParams(path=str(path), document=doc, **values)


def load_params(path: str | os.PathLike | None = None) -> FittedParams:
    """The fitted parameters (default: the packaged ``evobot_sim/params/evobot.json``)."""
    if path is None:
        return _load_default()
    return _load(Path(path))


@functools.lru_cache(maxsize=1)
def _load_default() -> FittedParams:
    return _load(default_params_path())


def _load(p: Path) -> FittedParams:
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"{p}: not a UTF-8 text file") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{p}: not valid JSON: {exc.msg} at line {exc.lineno}") from None
    return validate(doc, p)
