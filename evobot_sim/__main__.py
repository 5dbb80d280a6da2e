import sys

from evobot_sim.cli import main

sys.exit(main())
