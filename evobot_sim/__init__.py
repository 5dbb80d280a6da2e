"""evobot-sim: a physics-based bench for SOM-based storage and transfer of knowledge in RL.

Folders, each a part of the bench (learning lives in the top-level package :mod:`agents`,
world layouts in :mod:`arena`):

``robot/``        the EvoBot: URDF model, drive, IR sensors, gating, EKF, PyBullet world
``paper2d/``      the paper's 2D world and its simulation study
``studies/``      the robot studies and their checks
``calibration/``  real EvoBot logs, the fits, the validation report
``envs/``         gymnasium envs ``evobot_sim/PaperNav-v0`` and ``evobot_sim/EvoBot-v0`` (registered on import)
``runner``        independent jobs on a process pool or Ray, cached on disk, used by both studies
``goldens``       the return-curve regression goldens (``evobot-sim paper2d regenerate-goldens``)
``results``, ``plots``, ``render``, ``errors``, ``cli``, ``commands/``
"""
__version__ = "0.1.0"

from evobot_sim import envs  # noqa: E402,F401  registers the gymnasium envs (cheap: no pybullet)
