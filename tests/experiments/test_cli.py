"""A smoke test of every ``visloss`` command in a tiny size: it runs, exits 0, prints and writes what it says.

The numbers behind each command are checked elsewhere (test_reported_numbers, test_compare, test_sweep...);
here each command's wiring is: arguments reach the code, outputs land where the user asked.
"""

from __future__ import annotations

import json

import pytest

import estimators
from experiments import cli


def test_every_command_has_a_smoke_test():
    commands = set(cli.build_parser()._subparsers._group_actions[0].choices)
    tested = {"validate", "bench", "estimators", "scenarios", "run", "compare", "sweep", "sensitivity", "study",
              "export", "replay", "sweeps", "platforms"}  # export and replay: tests/experiments/logs/test_logs.py; sweeps: tests/experiments/test_newcomer.py
    # platforms: tests/experiments/test_platforms_command.py
    assert commands == tested, commands ^ tested


def test_estimators_lists_every_name_with_its_order(capsys):
    assert cli.main(["estimators"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == estimators.names()
    by = dict(zip(names, lines))
    assert "order=exact" in by["exact"] and "order=1" in by["euler"] and "order=4" in by["rk4"]
    assert "order=baseline" in by["hold-last"] and "learns_depth" in by["ekf"] and "provides_covariance" in by["ukf"]


def test_scenarios_lists_the_built_ins(capsys):
    assert cli.main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "paper-sim" in out and "exp-like" in out and ".toml" in out


def test_validate_quick(tmp_path, capsys):
    out = tmp_path / "v"
    assert cli.main(["validate", "--quick", "--estimators", "exact", "euler", "--out", str(out), "--no-progress"]) == 0
    assert "OK: exact within" in capsys.readouterr().out
    data = json.loads((out / "validate.json").read_text())
    assert data["config"]["cases"] == 10 and {r["estimator"] for r in data["rows"]} == {"exact", "euler"}
    assert (out / "validate.csv").is_file()


def test_bench_quick(capsys):
    assert cli.main(["bench", "--quick", "--estimators", "exact", "euler"]) == 0
    out = capsys.readouterr().out
    assert "exact" in out and "euler" in out


def test_run_writes_log_metrics_and_figures(tmp_path, capsys):
    from experiments.sim import scenario

    src = (scenario.SCENARIO_DIR / "paper-sim.toml").read_text().replace("max_steps = 1200", "max_steps = 60")
    path = tmp_path / "short.toml"
    path.write_text(src.replace('name = "paper-sim"', 'name = "short"'))
    out = tmp_path / "run"
    assert cli.main(["run", str(path), "--estimator", "euler", "--out", str(out), "--seed", "3"]) == 0
    assert "short with euler (seed 3)" in capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert m["estimator"] == "euler" and m["seed"] == 3 and m["steps"] == 60
    for name in ("log.npz", "log.json", "trajectory.png", "image_plane.png", "velocities.png", "risk.png",
                 "estimation_error.png"):
        assert (out / name).is_file(), name


def test_sensitivity_quick(tmp_path):
    out = tmp_path / "s"
    assert cli.main(["sensitivity", "--quick", "--out", str(out)]) == 0
    data = json.loads((out / "sensitivity.json").read_text())
    assert data["scenario"] == "exp-like" and data["loss_steps"] <= 100 and data["ranking"]


@pytest.mark.parametrize("study", ["depth", "switching", "ablation"])
def test_a_study_with_its_own_estimators_refuses_the_flag(study, tmp_path, capsys):
    """depth, switching and ablation run their own estimators: --estimators was dropped without a word."""
    assert cli.main(["study", study, "--estimators", "exact", "--quick", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"visloss: error: study {study} runs its own estimators") and len(err.splitlines()) == 1
    assert not (tmp_path / "s").exists()  # refused before anything ran


def test_one_estimator_named_twice_is_refused(tmp_path, capsys):
    assert cli.main(["validate", "--quick", "--estimators", "exact", "exact", "--out", str(tmp_path / "v")]) == 2
    assert capsys.readouterr().err == "visloss: error: --estimators names 'exact' twice\n"


def test_validate_quick_keeps_an_explicit_number_of_cases(tmp_path, capsys):
    assert cli.main(["validate", "--quick", "--cases", "3", "--estimators", "exact", "--out", str(tmp_path / "v"),
                     "--no-progress"]) == 0
    assert json.loads((tmp_path / "v" / "validate.json").read_text())["config"]["cases"] == 3


def test_a_negative_worker_count_names_the_rule(capsys):
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["sweep", "spec.toml", "--workers", "-3"])
    assert "must be an integer >= 1, got -3" in capsys.readouterr().err


def test_each_command_is_declared_by_its_module_and_dispatched_from_one_table():
    """One table: each entry's module declares the command's arguments and runs it; naming a command
    declares (and imports) only that one."""
    import importlib

    for name, command in cli.COMMANDS.items():
        module = importlib.import_module(command.module)
        assert callable(getattr(module, command.entry)), name
        assert command.arguments is None or callable(getattr(module, command.arguments)), name
    only = cli.build_parser(["compare", "--quick"])
    subs = only._subparsers._group_actions[0].choices
    assert list(subs) == list(cli.COMMANDS)
    assert [a.dest for a in subs["run"]._actions] == ["help"]  # not declared: not named
    assert "quick" in [a.dest for a in subs["compare"]._actions]


def test_sweep_report_is_a_declared_sub_action(capsys):
    from experiments.studies.sweep import Target

    parse = cli.build_parser().parse_args
    assert parse(["sweep", "report", "DIR"]).target == Target("DIR", report=True)
    assert parse(["sweep", "paper-sim-noise", "--seeds", "4"]).target == Target("paper-sim-noise")
    for words in (["report"], ["report", "a", "b"], ["a.toml", "b.toml"]):
        assert parse(["sweep", *words]).target.misuse.startswith("usage: visloss sweep SPEC.toml|NAME")
        assert cli.main(["sweep", *words]) == 2  # said in one line, as every mistake, before anything runs
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("visloss: error: sweep ") and "usage: visloss sweep" in err[0]
