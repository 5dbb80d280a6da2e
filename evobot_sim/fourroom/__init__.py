"""Barreto et al.'s four-room world (NIPS 2017, Section 5) as a second task family for the bench.

``world`` holds the dynamics (pure numpy, batched); ``features`` the reward features φ under
which every task's reward is linear (Eq. 2), the task weights w, and the state features of the
linear learners; ``task_env`` the adapter to :func:`agents.episodes.learn`; ``study`` the task
sequence experiment (Q-learning, SFQL, SOM advice and the rest on one sequence of tasks); ``fast_learn``
its learning loop compiled (on ``fast_q``, ``fast_sf`` and ``kernels``), with the reference's numbers.

This package uses :mod:`agents` only through its public names, as an outside user would.
"""
