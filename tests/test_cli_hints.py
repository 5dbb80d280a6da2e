"""The command line's hints: an unknown argument points to the subcommand's own --help; the
demo's help states the README's time budget."""

from __future__ import annotations

import pytest

from evobot_sim.cli import build_parser, main


@pytest.mark.parametrize("argv, hint", [
    (["render", "--bogus", "1"], "evobot-sim render --help"),
    (["kb", "info", "x.npz", "--bogus"], "evobot-sim kb info --help"),
    (["bench", "env", "--bogus"], "evobot-sim bench env --help"),
    (["--bogus"], "evobot-sim --help"),
])
def test_unrecognized_arguments_point_to_the_subcommands_help(capsys, argv, hint):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("evobot-sim: error: unrecognized arguments: --bogus")
    assert err[1] == f"  (see '{hint}')"


def test_a_bad_value_still_names_its_subcommand(capsys):
    with pytest.raises(SystemExit):
        main(["render", "--steps", "x"])
    assert "(see 'evobot-sim render --help')" in capsys.readouterr().err


def test_demo_help_states_the_time_budget():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    helps = {c.dest: c.help for c in sub._choices_actions}
    assert helps["demo"] == "the robot study at a reduced scale (≤ 5 minutes on 2 cores)"


def test_building_the_cli_loads_neither_pybullet_nor_the_env_nor_the_plots():
    """`evobot-sim --help` and argument errors answer at once: the subcommands import their studies'
    heavy parts (the PyBullet env, matplotlib, OpenCV) only when they run (evobot_sim/commands/__init__.py)."""
    import subprocess
    import sys

    code = ("import sys, evobot_sim.cli as c; c.build_parser(); "
            "heavy = [m for m in ('pybullet', 'evobot_sim.envs.evobot', 'matplotlib', 'cv2') if m in sys.modules]; "
            "assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)
