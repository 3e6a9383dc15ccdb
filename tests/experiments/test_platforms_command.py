"""``visloss platforms``: every registered platform with its inputs, configuration and closed forms, listed fast
(the arm's class is read, the Robotics Toolbox not imported)."""

from __future__ import annotations

import subprocess
import sys

from experiments import cli
from robot import platforms


def test_platforms_lists_each_with_its_inputs(capsys):
    assert cli.main(["platforms"]) == 0
    out = capsys.readouterr().out
    blocks = {line.split()[0]: line for line in out.splitlines() if "inputs:" in line}
    assert set(blocks) == set(platforms.names()) >= {"cart-pan", "cart-fixed", "free-camera", "panda"}
    assert "v [m/s], omega [rad/s], varpi [rad/s]" in blocks["cart-pan"]
    assert "omega_z [rad/s]" in blocks["free-camera"] and "qdot_7 [rad/s]" in blocks["panda"]
    assert "configuration: theta [rad]" in out and "points=eq6 lines=rigid" in out
    assert out.count("closed form:") == len(platforms.names())


def test_platforms_imports_no_toolbox():
    code = ("import sys; from experiments import cli; assert cli.main(['platforms']) == 0; "
            "assert 'roboticstoolbox' not in sys.modules, 'listing the arm imported the Robotics Toolbox'")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
