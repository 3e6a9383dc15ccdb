"""Stored runs cannot lie: ``compare`` reuses a stored run only when every file matches the checksum its
``run.json`` keeps, recomputes (and names) one that does not, and no command ends in a traceback on a
damaged log. Worker processes end with the comparison that started them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiments import cli
from experiments.sim import scenario as scenarios
from experiments.sim.runlog import RunLog
from experiments.studies import compare
from tests.helpers import ROOT



def small_source(name: str = "small", steps: int = 40) -> dict:
    """paper-sim, short, with a loss inside the run (so the errors the summary reports are not NaN)."""
    src = scenarios.load("paper-sim").source
    return {**src, "name": name, "max_steps": steps,
            "failures": [{**src["failures"][0], "start_step": 10, "length_steps": 15}]}


@pytest.fixture
def no_figures(monkeypatch):
    import experiments.plots.runs as runs

    monkeypatch.setattr(runs, "comparison_figures", lambda *a, **k: None)


def _compare(out: Path, names=("euler",)) -> list[dict]:
    return compare.run_compare([small_source()], list(names), out, progress=False, workers=1)


def _manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())


def test_run_json_keeps_the_sha256_of_each_stored_file(tmp_path, no_figures):
    _compare(tmp_path)
    folder = tmp_path / "runs" / "small" / "euler"
    stamp = json.loads((folder / compare.FINGERPRINT).read_text())
    import hashlib

    for name in ("log.npz", "log.json", "metrics.json"):
        assert stamp["files"][name] == hashlib.sha256((folder / name).read_bytes()).hexdigest(), name
    assert set(stamp["files"]) == set(compare.STORED_FILES)


def test_an_altered_log_is_named_and_recomputed(tmp_path, no_figures, monkeypatch):
    """One value of log.npz rewritten (a valid file, a plausible number): the summary must still report the
    run's own error, not the altered one (the issue's 2.77e3 px against 0.242)."""
    first = _compare(tmp_path)[0]
    folder = tmp_path / "runs" / "small" / "euler"
    with np.load(folder / "log.npz") as data:
        arrays = {k: data[k] for k in data.files}
    lost = np.flatnonzero(arrays["failure"])[3]
    arrays["s_est"][lost, 0] += 5.0  # 5 units of f: thousands of pixels
    np.savez_compressed(folder / "log.npz", **arrays)
    assert compare.row(RunLog.load(folder / "log.npz"), scenarios.from_dict(small_source()))["max_s_error_px"] > 100
    runs = []
    real = compare.closed_loop.run
    monkeypatch.setattr(compare.closed_loop, "run", lambda *a, **k: runs.append(a[1]) or real(*a, **k))
    again = _compare(tmp_path)[0]
    assert runs == ["euler"]  # recomputed, not reused
    assert again["max_s_error_px"] == first["max_s_error_px"] < 100
    m = _manifest(tmp_path)
    assert m["reused_runs"] == 0
    assert m["recomputed"] == [{"run": str(folder), "why": "log.npz does not match its checksum (altered or damaged)"}]
    # and the recomputed run is stored again with good checksums: the next rerun reuses it
    _compare(tmp_path)
    assert runs == ["euler"] and _manifest(tmp_path)["reused_runs"] == 1 and _manifest(tmp_path)["recomputed"] == []


@pytest.mark.parametrize("damage", ["flip", "truncate", "empty", "delete"])
@pytest.mark.parametrize("file", ["log.npz", "metrics.json", "log.json"])
def test_a_damaged_file_is_named_and_recomputed(tmp_path, no_figures, damage, file):
    first = _compare(tmp_path)[0]
    path = tmp_path / "runs" / "small" / "euler" / file
    data = path.read_bytes()
    if damage == "flip":
        path.write_bytes(data[:40] + bytes([data[40] ^ 0x10]) + data[41:])
    elif damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        path.unlink()
    again = _compare(tmp_path)[0]
    assert {k: v for k, v in again.items() if k != "us_per_step"} == {k: v for k, v in first.items() if k != "us_per_step"}
    (entry,) = _manifest(tmp_path)["recomputed"]
    assert entry["why"].startswith(file) and ("missing" if damage == "delete" else "checksum") in entry["why"]


def test_a_damaged_fingerprint_is_named_and_recomputed(tmp_path, no_figures):
    _compare(tmp_path)
    (tmp_path / "runs" / "small" / "euler" / compare.FINGERPRINT).write_text('{"scenario": ')
    _compare(tmp_path)
    (entry,) = _manifest(tmp_path)["recomputed"]
    assert entry["why"].startswith("run.json is unreadable")


def test_a_fingerprint_without_checksums_is_not_trusted(tmp_path, no_figures):
    """A run.json of the right configuration but no checksums (written by hand, or half a copy) is redone."""
    _compare(tmp_path)
    path = tmp_path / "runs" / "small" / "euler" / compare.FINGERPRINT
    stamp = json.loads(path.read_text())
    del stamp["files"]
    path.write_text(json.dumps(stamp))
    _compare(tmp_path)
    (entry,) = _manifest(tmp_path)["recomputed"]
    assert "no checksum" in entry["why"]


def test_another_configuration_is_rerun_without_a_word(tmp_path, no_figures):
    """A stored run of another seed is not damage: it is simply not this run."""
    compare.run_compare([small_source()], ["euler"], tmp_path, progress=False, workers=1, seed=5)
    _compare(tmp_path)
    assert _manifest(tmp_path)["recomputed"] == [] and _manifest(tmp_path)["reused_runs"] == 0


def test_the_cli_says_which_run_it_recomputed(tmp_path, capsys, monkeypatch, no_figures):
    path = tmp_path / "small.toml"
    path.write_text((scenarios.SCENARIO_DIR / "paper-sim.toml").read_text().replace('name = "paper-sim"', 'name = "small"')
                    .replace("max_steps = 1200", "max_steps = 30"))
    args = ["compare", "--scenario", str(path), "--estimators", "euler", "--out", str(tmp_path / "o"),
            "--no-progress", "--workers", "1"]
    assert cli.main(args) == 0
    (tmp_path / "o" / "runs" / "small" / "euler" / "log.npz").write_bytes(b"not a zip")
    capsys.readouterr()
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert f"recomputed {tmp_path / 'o' / 'runs' / 'small' / 'euler'}: log.npz does not match its checksum" in out


@pytest.mark.parametrize("damage", [b"", b"PK\x03\x04 broken", None])
def test_runlog_load_names_a_damaged_file(tmp_path, damage):
    log = RunLog("s", "exact", 0, {"t": np.arange(3.0)}, {"estimator_us_per_step": 1.0})
    path = log.save(tmp_path / "log.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage is None else damage)
    with pytest.raises(ValueError, match=r"log\.npz: damaged or not a visloss log"):
        RunLog.load(path)


def test_runlog_load_names_a_damaged_sidecar(tmp_path):
    log = RunLog("s", "exact", 0, {"t": np.arange(3.0)}, {"estimator_us_per_step": 1.0})
    path = log.save(tmp_path / "log.npz")
    path.with_suffix(".json").write_text('{"scenario": "s"}')
    with pytest.raises(ValueError, match=r"log\.json: damaged or not a visloss log \(KeyError: missing field"):
        RunLog.load(path)
    path.with_suffix(".json").write_text("{")
    with pytest.raises(ValueError, match=r"log\.json: damaged or not a visloss log"):
        RunLog.load(path)


@pytest.mark.parametrize("damage", ["flip", "truncate", "empty"])
def test_export_of_a_damaged_log_is_one_line(tmp_path, capsys, damage):
    run = tmp_path / "run"
    assert cli.main(["run", "paper-sim", "--estimator", "exact", "--no-figures", "--out", str(run), "--no-progress",
                     "--set", "max_steps=5"]) == 0
    path = run / "log.npz"
    data = path.read_bytes()
    path.write_bytes({"flip": data[:60] + bytes([data[60] ^ 0xFF]) + data[61:], "truncate": data[:100], "empty": b""}[damage])
    capsys.readouterr()
    code = cli.main(["export", str(run), "--out", str(tmp_path / "log.csv"), "--format", "csv"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("visloss: error: ") and err.count("\n") == 1 and "log.npz" in err, err


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[-1][0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc and ps --ppid")
def test_workers_end_when_compare_is_killed(tmp_path):
    """SIGKILL of the main process (it cannot terminate its pool): each worker notices and ends itself
    instead of finishing its runs on cores nobody asked for."""
    # two tasks of two filter runs each (seconds a run): a worker without a watchdog would go on for many seconds
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", "compare", "--scenario", "exp-like",
                             "--scenario", "paper-sim", "--estimators", "ukf", "ekf", "--workers", "2", "--no-progress",
                             "--out", str(tmp_path / "o")], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    workers: list[int] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        # the spawned pool's workers (the resource tracker is a child too, and ends by itself)
        workers = [c for c in _children(proc.pid)
                   if "spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes().decode(errors="replace")]
        if len(workers) == 2:
            break
        time.sleep(0.2)
    assert len(workers) == 2, "the pool never started"
    time.sleep(1.0)  # the workers are in their runs
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 3  # the watchdog looks every 0.5 s
    while time.monotonic() < deadline and any(map(_alive, workers)):
        time.sleep(0.1)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, "orphaned workers kept running"


# --- the one runner: its integrity rule and its backends -------------------------------------------------

def test_split_stored_reuses_what_verifies_and_names_what_fails(tmp_path):
    from experiments.studies import runner

    (tmp_path / "a").write_bytes(b"data")
    kept = runner.file_checksums(tmp_path, ["a"])
    assert runner.check_files(tmp_path, kept) is None
    (tmp_path / "a").write_bytes(b"date")
    assert runner.check_files(tmp_path, kept) == "a does not match its checksum (altered or damaged)"
    assert runner.check_files(tmp_path, {"b": kept["a"]}) == "b is missing"
    checks = {"ok": ("value", None), "none": (None, None), "bad": (None, "damaged")}
    found = runner.split_stored(["ok", "none", "bad"], checks.get)
    assert found.reused == [(0, "value")] and found.todo == [1, 2] and found.damaged == [(2, "damaged")]


def test_every_backend_gives_the_same_results():
    from experiments.studies import runner

    tasks = [(i, 10) for i in range(5)]
    inline = list(runner.execute(divmod, tasks))
    assert inline == [(i, divmod(*t)) for i, t in enumerate(tasks)]
    assert sorted(runner.execute(divmod, tasks, "pool", workers=2)) == inline
    with pytest.raises(ValueError, match="backend must be one of inline, pool, dask"):
        list(runner.execute(divmod, tasks, "threads"))
