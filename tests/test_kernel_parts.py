"""``bench kernel --parts``: its record is the real run, and its part kernels compute what the production step does.

No timing is asserted: speed is measured by the bench, never tested.
"""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

from agents.exploration.strategies import EpsilonGreedy
from agents.qlearning.kernels import TRACE_FLOOR, SparseTraces
from evobot_sim.cli import main
from evobot_sim.commands import bench_kernel_parts as bkp
from evobot_sim.paper2d import kernel_parts as kp
from evobot_sim.paper2d.fast_learn import learn_compiled
from evobot_sim.paper2d.nav import EndMask
from evobot_sim.paper2d.world_kernel import WorldArrays

ARGS = types.SimpleNamespace(agents=3, seed=4, epsilon=0.5, episodes=3, max_steps=150)


@pytest.fixture(scope="module")
def recorded():
    c, world, spec, P, env, learner, rng = bkp.job_setting(ARGS)
    rec = kp.record_steps(env, learner, ARGS.epsilon, ARGS.episodes, rng, ARGS.max_steps)
    return c, env, rec


def test_the_record_is_the_production_run(recorded):
    _, env, rec = recorded
    c, world, spec, P, env2, learner, rng = bkp.job_setting(ARGS)
    log = learn_compiled(env2, learner, 0, EndMask(EpsilonGreedy(ARGS.epsilon)), ARGS.episodes, rng,
                         max_steps=ARGS.max_steps)
    assert np.array_equal(log.steps, rec.steps)
    assert np.array_equal(learner.W.reshape(rec.W.shape), rec.W)
    assert rec.agent_steps == int(log.steps.sum())


def test_the_parts_replay_the_step(recorded):
    c, env, rec = recorded
    q = c.qlambda
    wa = WorldArrays(env)
    B, A, F = rec.W.shape
    # the trace update replayed over the record gives the run's weights bit for bit
    W = rec.W0.copy()
    tr = SparseTraces(B, A * F)
    kp.part_trace(W, rec.action, rec.act_s, rec.na_s, rec.q, rec.qn, rec.rew, rec.reach, rec.active, rec.start,
                  q.alpha, q.gamma, q.gamma * q.lam, q.cut_traces, q.step_cap, q.trace == "accumulating", TRACE_FLOOR,
                  tr.slot, tr.idx, tr.val, tr.n)
    assert np.array_equal(W, rec.W)
    # Q at the first step is the production step's (the weights are still the initial ones)
    qs, qn = np.empty_like(rec.q), np.empty_like(rec.qn)
    kp.part_q(rec.W0, rec.act_s, rec.na_s, rec.act_n, rec.na_n, qs, qn)
    assert np.array_equal(qs[0], rec.q[0]) and np.array_equal(qn[0], rec.qn[0])
    # the world's step and the features of s'
    total = kp.part_world(rec.pos, rec.action, wa.moves, wa.free_lo, wa.free_hi, wa.centers, wa.radii, wa.req,
                          wa.n_req, wa.rewards, env.bits.shape[1])
    assert total == float(rec.rew.sum())
    out = np.zeros_like(rec.act_n)
    kp.part_features(rec.pos_n, rec.bits_n, wa.low, wa.scale, wa.top, wa.offset, wa.onehot, wa.n_env, out)
    mask = np.arange(rec.act_n.shape[2]) < rec.na_n[..., None]
    assert np.array_equal(out[mask], rec.act_n[mask])
    # the bookkeeping ends exactly the recorded episodes; the rest runs
    n_end = kp.part_bookkeeping(rec.q, rec.qn, rec.rew, rec.reach, rec.active, rec.act_n, rec.na_n, q.gamma,
                                ARGS.max_steps, q.max_abs_value)
    assert n_end == B * ARGS.episodes
    assert np.isfinite(kp.minimal_step(rec.W0.copy(), rec.act_s, rec.na_s, rec.act_n, rec.na_n, rec.action, rec.rew,
                                       rec.reach, rec.active, q.alpha, q.gamma))
    assert kp.part_draws(rec.q, np.full(B, 0.5), np.random.default_rng(0)) >= 0
    assert kp.part_advice(np.ones((B, A, F)), rec.act_s, rec.na_s, rec.q, np.random.default_rng(0)) >= 0


def test_bench_kernel_parts_runs_small(capsys):
    code = main(["bench", "kernel", "--parts", "--agents", "2", "--episodes", "2", "--max-steps", "40", "--repeat", "1",
                 "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["record_is_the_real_run"] is True
    assert all(v >= 0 for v in res["us_per_agent_step"].values())
    assert "real step (learn_compiled)" in res["us_per_agent_step"]
