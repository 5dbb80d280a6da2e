"""The physics floor of a robot run: the machine's raw control-step rate, measured in the run.

Every robot command that runs physics (Karimpanal & Bouffanais, Sec. 4.2: the EvoBot
in its 1.8 m arena, actions at ~3 Hz) can state its wall time as a multiple of the
least it could take on this machine: ``floor = control steps / (workers x raw rate)``.

The raw rate is measured in the same run, on the same scene, at its start and at its end (a shared
machine's speed drifts, by up to 1.6x within minutes on the VMs seen), and the faster is taken: a
:class:`evobot_sim.robot.world.World` of the same arena and physics profile, seeded
random commands (a held step among the five actions), each control step being
exactly what the env cannot do without -- :meth:`World.step` (the motor command and
the control step's physics) and the three IR rays (``IRSensors.true_distances``) --
the raw loop of ``evobot-sim bench env``.  The robot is put at a fresh random free
pose every ``block`` steps (untimed), so the loop sees open floor and wall contacts
as the runs do.

:func:`raw_rate` returns control steps per second of the clock given (wall clock by
default: the floor is for a wall time); :func:`floor_report` turns a run's control
steps, workers, wall time and that rate into the multiple, a summary dict and one line
to print; :func:`physics_stages` splits a run's stages (seconds and control steps each) into
their physics at that rate and the rest.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from evobot_sim.errors import InputError

__all__ = ["DRIFT", "RawRate", "raw_loop", "raw_rate", "floor_rate", "floor_report", "measured_floor", "physics_stages"]


@dataclass(frozen=True)
class RawRate:
    """A raw-loop measurement: ``steps`` control steps in ``seconds`` of the clock."""

    physics: str
    steps: int
    seconds: float

    @property
    def rate(self) -> float:
        """Control steps per second."""
        return self.steps / self.seconds


def raw_loop(world, n: int, rng: np.random.Generator) -> int:
    """``n`` raw control steps on ``world`` (random commands, ``None`` = hold); returns ``n``.

    Each step is one :meth:`World.step` and one ray query of the three IR sensors.
    """
    step, rays = world.step, world.ir.true_distances
    commands = rng.integers(0, 6, n).tolist()  # 5: a held step
    done = 0
    for c in commands:
        step(None if c == 5 else c)
        rays()
        done += 1
    return done


def raw_rate(physics: str = "default", seconds: float = 2.0, arena="evobot", seed: int = 0,
             block: int = 30, clock: Callable[[], float] = time.perf_counter, world=None) -> RawRate:
    """Measure the raw control-step rate for at least ``seconds`` of ``clock``.

    Blocks of ``block`` steps from fresh random free poses until the timed total
    reaches ``seconds`` (at least one block).  ``world``: an existing
    :class:`~evobot_sim.robot.world.World` to use (its physics profile is reported),
    else one of ``arena`` and ``physics`` is made and closed.
    """
    if not (seconds > 0 and block >= 1):
        raise InputError(f"the raw loop needs seconds > 0 and block >= 1, got {seconds!r}, {block!r}")
    own = world is None
    if own:
        from evobot_sim.robot.world import World

        world = World(arena, physics=physics)
    try:
        rng = np.random.default_rng(seed)
        steps, total = 0, 0.0
        while total < seconds or steps == 0:
            world.place_robot(world.random_free_pose(rng))
            t = clock()
            steps += raw_loop(world, block, rng)
            total += clock() - t
        return RawRate(world.physics, steps, total)
    finally:
        if own:
            world.close()


#: a raw rate that moved by more than this between the run's start and end is reported as drift
DRIFT = 0.15


def floor_report(control_steps: int, workers: int, wall_s: float, rate: float,
                 stages: Mapping[str, float] | None = None, measured: Sequence[float] = (),
                 cached_steps: int = 0) -> tuple[dict, str]:
    """A run's wall time against its physics floor ``control_steps / (workers x rate)``.

    ``stages``: optional seconds per stage summed over the workers (e.g. physics, EKF,
    sensors, features, learning, advice, checks; :func:`physics_stages`); what ``workers x wall_s``
    leaves over is reported as ``pool overhead``: workers idle while a pool's last jobs run, the work
    done in the calling process between pools (the report, ...), process start-up.  Returns the summary dict (keys
    ``control_steps``, ``workers``, ``raw_steps_per_s``, ``floor_s``, ``wall_s``,
    ``floor_multiple`` and, with stages, ``stages_s``) and one line to print.

    ``measured``: the raw rates measured in the run (at its start and its end), of which ``rate`` is the
    fastest (:func:`floor_rate`): they go into the summary (``raw_steps_per_s_measured``) and the line,
    which also says when they differ by more than :data:`DRIFT` (a shared machine whose speed drifted:
    the multiple is then uncertain by about as much).

    ``control_steps`` are the steps of physics this run made; ``cached_steps``, those of the jobs it read
    from the cache instead (no physics ran for them: they are not in the floor, and the line says how many;
    a run that made none has no floor, ``floor_multiple`` NaN).
    """
    if control_steps < 0 or cached_steps < 0 or workers < 1 or not rate > 0 or not wall_s >= 0:
        raise InputError(f"floor needs control_steps, cached_steps >= 0, workers >= 1, rate > 0, wall >= 0; got "
                         f"{control_steps!r}, {cached_steps!r}, {workers!r}, {rate!r}, {wall_s!r}")
    floor = control_steps / (workers * rate)
    multiple = wall_s / floor if floor > 0 else float("nan")
    out = {"control_steps": int(control_steps), "workers": int(workers), "raw_steps_per_s": float(rate),
           "floor_s": floor, "wall_s": float(wall_s), "floor_multiple": multiple}
    if control_steps == 0:
        line = f"wall {wall_s:.1f} s; no physics ran (every job came from the cache): no physics floor"
    else:
        line = (f"wall {wall_s:.1f} s = {multiple:.2f}x the physics floor ({control_steps:,} control steps / "
                f"({workers} workers x {rate:.0f} raw steps/s) = {floor:.1f} s)")
    if cached_steps:
        out["control_steps_cached"] = int(cached_steps)
        if control_steps:
            line += f"; {cached_steps:,} control steps of jobs from the cache not counted"
    if len(measured) > 1:
        out["raw_steps_per_s_measured"] = [float(r) for r in measured]
    if len(measured) > 1 and control_steps:
        line += f"; raw steps/s {' at the start, '.join(f'{r:.0f}' for r in measured)} at the end, the fastest taken"
        drift = max(measured) / min(measured) - 1.0
        if drift > DRIFT:
            line += f" (the machine's speed drifted {100 * drift:.0f} % during the run: the multiple is as uncertain)"
    if stages:
        st = {k: float(v) for k, v in stages.items()}
        st["pool overhead"] = workers * wall_s - sum(st.values())
        out["stages_s"] = st
        busy = workers * wall_s
        if control_steps:
            line += "; " + ", ".join(f"{k} {v:.1f} s ({100 * v / busy:.0f} %)" for k, v in st.items())
    return out, line


def steps_run(results: Sequence[dict], times: Sequence) -> int:
    """The control steps of the jobs that ran, not read from the cache: every result's ``steps`` summed, over
    the jobs whose :class:`~evobot_sim.runner.JobTime` is not ``cached`` (``times``: ``run_jobs(..., times=)``)."""
    return sum(int(np.sum(r["steps"])) for r, t in zip(results, times) if "steps" in r and not t.cached)


def floor_rate(rates: Sequence[float]) -> float:
    """The raw rate a run's floor is taken at: the fastest of those measured in it (at its start and end),
    so the floor is the least the run could have taken on this machine."""
    if not rates or not all(r > 0 for r in rates):
        raise InputError(f"floor_rate needs raw rates > 0, got {list(rates)!r}")
    return float(max(rates))


def physics_stages(stages: Mapping[str, tuple[float, int]], rate: float) -> dict[str, float]:
    """A run's stages, ``{name: (seconds, control steps)}`` summed over its workers, as seconds: first
    ``physics``, every stage's control steps at the raw ``rate``, then each stage's seconds beyond its physics
    (e.g. the target runs' env overhead, learning and advice), for :func:`floor_report`'s ``stages``.

    The rate is measured in the calling process (:func:`measured_floor`: the faster of the run's start and end); a
    stage whose jobs ran faster than the raw loop did (a quieter moment on a shared machine) shows a negative rest.
    """
    if not rate > 0:
        raise InputError(f"physics_stages needs a raw rate > 0, got {rate!r}")
    out = {"physics": sum(steps for _, steps in stages.values()) / rate}
    for name, (seconds, steps) in stages.items():
        out[f"{name} beyond physics" if steps else name] = seconds - steps / rate
    return out


def measured_floor(control_steps: int, workers: int, wall_s: float, physics: str, arena="evobot",
                   seconds: float = 2.0, before: float | None = None,
                   stages: Mapping[str, tuple[float, int]] | None = None, cached_steps: int = 0) -> tuple[dict, str]:
    """:func:`floor_report` of a run that just ended, at the raw rate measured now (:func:`raw_rate`, ``seconds``
    of wall clock on the run's arena and physics profile) or ``before`` it started, whichever is faster;
    ``stages`` (``{name: (seconds, control steps)}``) split at that rate (:func:`physics_stages`)."""
    if control_steps == 0 and before is not None:  # nothing ran (all from the cache): no second measurement
        rates = [before]
    else:
        rates = [*([] if before is None else [before]), raw_rate(physics, seconds=seconds, arena=arena).rate]
    rate = floor_rate(rates)
    return floor_report(control_steps, workers, wall_s, rate, stages=None if stages is None else
                        physics_stages(stages, rate), measured=rates, cached_steps=cached_steps)
