"""The EvoBot bench: the robot, its drive, IR sensors, safe-action gating, pose estimate and PyBullet arena.

Modules, bottom up (each imports only those above it):

``model``
    the URDF read once with yourdfpy (:class:`~evobot_sim.robot.model.RobotModel`): the only place the
    robot's dimensions come from.
``body``
    the robot in a PyBullet client (:class:`~evobot_sim.robot.body.RobotHandle`).
``features``, ``reward``
    the robot's feature specs (803 bins, tiles, tabular, the gate block) and its task family's reward.
``drive``
    the five actions of Section 4.2 as track speeds, and the control step (physics rate vs
    control rate, :class:`~evobot_sim.robot.drive.ControlTiming`).
``sensors``
    the three IR rays 72° apart on ``rayTestBatch`` and their noise model.
``gating``
    safe actions near obstacles (Section 4.2: unsafe actions do not move the robot).
``params``
    the fitted noise parameters (``evobot_sim/params/evobot.json``, from :mod:`evobot_sim.calibration`).
``localization``, ``localization_profiles``
    the pose EKF (filterpy) and the fitted sensor profiles it fuses.
``world``
    the 1.8 m arena with white obstacles in PyBullet DIRECT mode
    (:class:`~evobot_sim.robot.world.World`, :func:`~evobot_sim.robot.world.resolve_layout`).

The gymnasium env on top of these is :class:`evobot_sim.envs.evobot.EvoBotEnv`.

PyBullet is imported inside the functions that talk to a physics client (in ``drive``,
``body``, ``sensors``, ``world``, ``localization_profiles``), not at the top of those modules,
so that what only reads them — the CLI, the gymnasium registration (``tests/test_evobot_env.py``
checks it), a study's planning and report in the main process (layouts, timing, the URDF
model, the planner's grid) — does not load PyBullet; only the processes that simulate do.
"""
