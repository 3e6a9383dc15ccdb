"""``--set KEY=VALUE`` on ``visloss run`` and ``compare``: the same paths, types and field-named errors as the TOML."""

from __future__ import annotations

import json

import pytest

from experiments import cli
from experiments.sim import overrides, scenario as scenarios

PAPER = scenarios.load("paper-sim").source


@pytest.mark.parametrize("text, expected", [
    ("camera.feature_noise_px=0.5", ("camera.feature_noise_px", 0.5)),
    ("max_steps = 30", ("max_steps", 30)),
    ("start.pose=[0.0, 1.0, 0.1]", ("start.pose", [0.0, 1.0, 0.1])),
    ("measurement=image", ("measurement", "image")),  # a bare word is a string
    ('measurement="image"', ("measurement", "image")),
    ("failures.0.length_steps=100", ("failures.0.length_steps", 100)),
    ("control.kv=true", ("control.kv", True)),  # parsed as TOML; the scenario check refuses it below
])
def test_parse(text, expected):
    assert overrides.parse(text) == expected


@pytest.mark.parametrize("text", ["camera.feature_noise_px", "=3", "max_steps=", "name=two words"])
def test_parse_refuses_what_is_not_key_equals_value(text):
    with pytest.raises(scenarios.ScenarioError, match=r"^--set "):
        overrides.parse(text)


def test_apply_sets_each_path_and_checks_the_result():
    sc = overrides.apply(PAPER, ["camera.feature_noise_px=0.5", "failures.0.length_steps=100", "max_steps=300"])
    camera = sc.robot.camera
    assert camera.feature_noise_px == 0.5 and camera.failures[0].length_steps == 100 and sc.run.max_steps == 300
    assert scenarios.load("paper-sim").camera.feature_noise_px == 0.0  # the built-in source is not changed
    assert overrides.apply(PAPER, None).source == PAPER


@pytest.mark.parametrize("items, pattern", [
    (["camera.noise=0.5"], r"^with --set camera\.noise=0\.5: \[camera\] has no field 'noise'; valid fields: .*feature_noise_px"),
    (["control.kv=fast"], r"control\.kv must be a number, got 'fast'"),
    (["control.kv=true"], r"control\.kv must be a number, got True"),
    (["max_steps=2.5"], r"max_steps must be an integer, got 2\.5"),
    (["failures.3.length_steps=10"], r"^override 'failures\.3\.length_steps': failures\.3 is not an index of that array"),
    (["seed.x=1"], r"^override 'seed\.x': seed is not a table"),
    (["camera..f=1"], r"an empty name in the dotted path"),
])
def test_apply_names_the_bad_field(items, pattern):
    with pytest.raises(scenarios.ScenarioError, match=pattern):
        overrides.apply(PAPER, items)


def test_an_index_into_an_array_the_file_lacks_says_so():
    """Without [[failures]], failures.0.x used to become a table {'0': ...} and fail as 'not an array of tables'."""
    bare = {k: v for k, v in PAPER.items() if k != "failures"}
    with pytest.raises(scenarios.ScenarioError, match=r"^override 'failures\.0\.length_steps': the scenario has no "
                                                      r"failures to index; give the whole array, as in --set 'failures=\[\{\.\.\.\}\]'$"):
        overrides.apply(bare, ["failures.0.length_steps=50"])
    sc = overrides.apply(bare, ["failures=[{start_step = 10, length_steps = 5}]"])
    assert (sc.robot.camera.failures[0].start_step, sc.robot.camera.failures[0].length_steps) == (10, 5)


def test_run_with_set_writes_the_overridden_scenario(tmp_path, capsys):
    out = tmp_path / "r"
    code = cli.main(["run", "paper-sim", "--set", "max_steps=15", "--set", "camera.feature_noise_px=0.25",
                     "--no-figures", "--out", str(out)])
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["steps"] == 15
    config = json.loads((out / "log.json").read_text())["config"]  # the scenario as run
    assert config["camera"]["feature_noise_px"] == 0.25 and config["max_steps"] == 15
    capsys.readouterr()


@pytest.mark.parametrize("command", [["run", "paper-sim"], ["compare", "--scenario", "paper-sim", "--estimators", "exact"]])
@pytest.mark.parametrize("setting, words", [("camera.noise=1", "[camera] has no field 'noise'"),
                                            ("control.kv=abc", "control.kv must be a number, got 'abc'"),
                                            ("noequals", "expected KEY=VALUE")])
def test_a_bad_set_is_one_line_and_exit_2(tmp_path, capsys, command, setting, words):
    code = cli.main([*command, "--set", setting, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("visloss: error: ") and words in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()  # refused before any work
