"""The power of a two-sample comparison of the robot study's arms: the minimum detectable difference.

A negative answer ("SOM advice reaches no more goals than the controls", Section 4.2's targets)
is only as strong as the smallest difference the protocol could have seen.  For a two-sided
Welch comparison of two arms' per-run measures at level α (95 %: α = 0.05) and power 1 − β
(80 %), the minimum detectable difference is

    MDD = (t_{1−α/2, ν} + t_{1−β, ν}) · sqrt(s₁²/n₁ + s₂²/n₂)

with ν the Welch–Satterthwaite degrees of freedom of the measured SDs s₁, s₂ and run counts
n₁, n₂ (the normal-limit constant 1.96 + 0.8416 = 2.80 at large ν).  A measured gain below its
MDD is "not detectable with this protocol", not "absent".

:func:`power_table` is the study's table of it: every arm's gain over ε-greedy in goals per run
(and, under the "eval" protocol, in the evaluation measures of :mod:`evobot_sim.studies.evaluation`;
under "starts", in the reach share and time to the goal of :mod:`evobot_sim.studies.controlled_starts`)
beside its 95 % Welch half-width and its MDD, for ``power.csv`` and the summary's ``power``.

The t quantile is :func:`scipy.stats.t.ppf` when scipy is installed; otherwise the Cornish–Fisher
expansion of the normal quantile (Abramowitz & Stegun 26.7.5; within 4·10⁻³ of the exact value
for ν ≥ 3, 10⁻³ for ν ≥ 4).
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

from evobot_sim.results import Table
from evobot_sim.studies.controlled_starts import STARTS_MEASURES, starts_measure
from evobot_sim.studies.evaluation import EVAL_MEASURES, eval_measure

try:
    from scipy import stats as _stats
except ImportError:  # scipy is not a dependency of the package: the expansion below stands in
    _stats = None

__all__ = ["LOWER_IS_BETTER", "mdd_row", "power_table", "protocol_measures", "run_measure", "t_quantile", "visibility",
           "welch_df", "welch_mdd"]

BASELINE = "epsilon_greedy"
LOWER_IS_BETTER = ("eval_time_s", "time_to_goal_s")  # the times to the goal


def protocol_measures(protocol: str) -> list[str]:
    """The per-run measures a protocol reports: goals per run, and its own (evaluation or controlled starts)."""
    return ["goals"] + {"eval": list(EVAL_MEASURES), "starts": list(STARTS_MEASURES)}.get(protocol, [])


def run_measure(run: dict, measure: str, k: int, control_hz: float) -> float:
    """One run's measure on target ``k``: the goals, or one of the protocols' own measures."""
    if measure == "goals":
        return float(run["goals"][k])
    if measure in STARTS_MEASURES:
        return starts_measure(run, measure, k)
    return eval_measure(run, measure, k, control_hz)


def welch_df(va: float, na: int, vb: float, nb: int) -> float:
    """Welch–Satterthwaite degrees of freedom from the variances of the two means (va = s_a²/n_a)."""
    den = va**2 / (na - 1) + vb**2 / (nb - 1)
    return float((va + vb) ** 2 / den) if den > 0 else float("inf")


def t_quantile(p: float, df: float) -> float:
    """The ``p`` quantile of Student's t with ``df`` (real, > 0) degrees of freedom."""
    if not math.isfinite(df):
        return NormalDist().inv_cdf(p)
    if _stats is not None:
        return float(_stats.t.ppf(p, df))
    return _t_quantile_expansion(p, df)


def _t_quantile_expansion(p: float, df: float) -> float:
    z = NormalDist().inv_cdf(p)
    g1 = (z**3 + z) / 4
    g2 = (5 * z**5 + 16 * z**3 + 3 * z) / 96
    g3 = (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384
    g4 = (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / 92160
    return float(z + g1 / df + g2 / df**2 + g3 / df**3 + g4 / df**4)


def welch_mdd(sa: float, na: int, sb: float, nb: int, level: float = 0.95, power: float = 0.8) -> float:
    """The minimum detectable difference of mean(a) − mean(b) (module docstring) from the SDs and run counts.

    NaN if either arm has fewer than 2 runs; 0 when both SDs are 0 (any difference is detected).
    """
    if na < 2 or nb < 2 or not (np.isfinite(sa) and np.isfinite(sb)):
        return float("nan")
    va, vb = sa * sa / na, sb * sb / nb
    if va + vb == 0:
        return 0.0
    df = welch_df(va, na, vb, nb)
    return float((t_quantile(1 - (1 - level) / 2, df) + t_quantile(power, df)) * math.sqrt(va + vb))


def mdd_row(a, b) -> dict:
    """Two arms' per-run measures ``a``, ``b``: the difference of the means, its 95 % Welch half-width, the MDD
    (95 % level, 80 % power) and the run counts."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) < 2 or len(b) < 2:
        return {"diff": None, "ci95": None, "mdd": None, "n": [len(a), len(b)]}
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    df = welch_df(va, len(a), vb, len(b))
    hw = t_quantile(0.975, df) * math.sqrt(va + vb) if va + vb > 0 else 0.0
    return {"diff": round(float(a.mean() - b.mean()), 3), "ci95": round(float(hw), 3),
            "mdd": round(welch_mdd(a.std(ddof=1), len(a), b.std(ddof=1), len(b)), 3), "n": [len(a), len(b)],
            "df": round(df, 2) if math.isfinite(df) else None}


def power_table(out, targets, runs: dict, protocol: str, control_hz: float) -> tuple[dict, list]:
    """``{target: {arm: {measure: mdd_row}}}`` of every arm of ``runs`` (its runs, by arm) against ε-greedy, and
    ``power.csv`` in ``out`` (empty, and no file, without ε-greedy)."""
    if not runs.get(BASELINE):
        return {}, []
    measures = protocol_measures(protocol)

    def values(a: str, m: str, k: int) -> np.ndarray:
        return np.array([run_measure(r, m, k, control_hz) for r in runs[a]])

    table, rows = {}, []
    for k, t in enumerate(targets):
        table[t] = {}
        for a in runs:
            if a == BASELINE or not runs.get(a):
                continue
            table[t][a] = {}
            for m in measures:
                e = table[t][a][m] = mdd_row(values(a, m, k), values(BASELINE, m, k))
                if e["diff"] is None:
                    continue
                lo, hi = e["diff"] - e["ci95"], e["diff"] + e["ci95"]
                e["verdict"] = "higher" if lo > 0 else "lower" if hi < 0 else "n.s."
                rows.append([t, a, m, e["diff"], e["ci95"], e["mdd"], *e["n"], e["verdict"]])
    return table, [Table(out / "power.csv", ["target", "arm", "measure", "diff_minus_epsilon_greedy", "ci95_welch",
                                             "mdd_95_80", "runs_arm", "runs_epsilon_greedy", "verdict"], rows)]


def visibility(table: dict, arms=("own_goal_source", "planner_advice")) -> dict:
    """Can the protocol see goal knowledge?  Per positive control and measure: the targets on which its gain over
    ε-greedy is significant (95 % CI above 0; below 0 for the time to the goal) and whether that is every target."""
    out = {}
    for a in arms:
        per = {t: m[a] for t, m in table.items() if a in m}
        if not per:
            continue
        measures = list(next(iter(per.values())))
        out[a] = {}
        for m in measures:
            good = "lower" if m in LOWER_IS_BETTER else "higher"
            seen = [t for t, e in per.items() if e[m].get("verdict") == good]
            out[a][m] = {"targets_seen": seen, "every_target": len(seen) == len(per)}
    return out
