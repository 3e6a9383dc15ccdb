"""The plugin of the docs' tutorial (``examples/visloss-midpoint``), installed as a user would and run
through the shared estimator suite, the registry and a closed-loop run."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from tests.helpers import ROOT

EXAMPLE = ROOT / "examples" / "visloss-midpoint"


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The example installed (with its entry point) into a folder of its own, put on PYTHONPATH."""
    target = tmp_path_factory.mktemp("plugin")
    done = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(EXAMPLE)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.fail(f"pip could not install the example plugin:\n{done.stdout}\n{done.stderr}")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")])}


def _run(env, *argv, timeout=600):
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env, cwd=ROOT, timeout=timeout)


def test_the_registry_finds_the_installed_plugin(installed):
    done = _run(installed, "-m", "experiments.cli", "estimators")
    assert done.returncode == 0, done.stderr
    assert any(line.split()[:2] == ["midpoint", "order=2"] for line in done.stdout.splitlines())


def test_the_shared_estimator_suite_passes_on_the_plugin(installed):
    done = _run(installed, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/estimators/test_estimator_contract.py", "-k", "midpoint")
    assert done.returncode == 0, done.stdout[-3000:]
    passed = int(done.stdout.strip().splitlines()[-1].split(" passed")[0].split()[-1])
    assert passed >= 40  # every parametrized check of the suite ran on it


def test_a_closed_loop_run_with_the_plugin(installed, tmp_path):
    done = _run(installed, "-m", "experiments.cli", "run", "paper-sim", "--estimator", "midpoint", "--no-figures",
                "--out", str(tmp_path / "r"))
    assert done.returncode == 0, done.stderr
    assert "paper-sim with midpoint (seed 0): success" in done.stdout
