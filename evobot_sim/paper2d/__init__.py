"""The paper's 2D navigation world and its simulation study (Section 4.1, figures 1-7).

``world``
    the kinematic 2D world (9 actions, 6 units/s, 200 ms steps; :class:`~evobot_sim.paper2d.world.KinematicWorld2D`).
``nav``
    goal navigation tasks over that world for the batched learning loop.
``study``
    the study itself: task discovery, the task sequences per strategy (:func:`~evobot_sim.paper2d.study.run_paper2d`,
    :class:`~evobot_sim.paper2d.study.Paper2DConfig`).
``figures``, ``report``
    figures 1-4 and the study's report.
``ppr``, ``storage``
    figure 5 (probabilistic policy reuse) and figures 6-7 (knowledge-base scaling).
``controls``, ``gsom_rules``
    controls the paper left out, and the GSOM's two growth rules.

The gymnasium env of this world is :class:`evobot_sim.envs.paper_nav.PaperNavEnv`.
"""
