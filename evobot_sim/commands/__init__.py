"""The ``evobot-sim`` subcommands, one module each (wired up in :mod:`evobot_sim.cli`).

The one place the bench imports inside functions on purpose: a subcommand module imports its study
(numpy kernels, numba, matplotlib, PyBullet) inside ``run``, so ``evobot-sim --help`` and the argument
checks answer at once and a bad flag costs nothing.  (PyBullet itself is imported where it is called,
everywhere: its import prints a banner and the robot's tables are used without a physics client.)
The study modules a subcommand imports at its top for their names (the robot study, the source
check: strategy lists, defaults) keep that promise with them: matplotlib (:mod:`evobot_sim.plots`,
:mod:`evobot_sim.results`, the robot study's report) and the PyBullet env (filterpy, scipy) are
imported where a figure is drawn or the robot driven.
"""
