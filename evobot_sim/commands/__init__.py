"""The ``evobot-sim`` subcommands, one module each (wired up in :mod:`evobot_sim.cli`)."""
