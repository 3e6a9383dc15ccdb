"""Provenance: strict JSON (never NaN or Infinity), manifests, the output-folder check, the timer."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from experiments import provenance
from experiments.sim import metrics


def _strict(text: str):
    def refuse(name):
        raise AssertionError(f"{name} in strict JSON")

    return json.loads(text, parse_constant=refuse)


@dataclasses.dataclass(frozen=True)
class Point:
    x: float
    tags: tuple = ("a",)


def test_json_safe_converts_everything_a_result_holds():
    data = {"arr": np.array([[1.0, np.inf], [np.nan, -2.5]]), "path": Path("/tmp/x"), "point": Point(np.nan),
            3: (np.int64(7), np.bool_(False)), "nested": [{"v": -math.inf}]}
    assert provenance.json_safe(data) == {"arr": [[1.0, None], [None, -2.5]], "path": "/tmp/x",
                                          "point": {"x": None, "tags": ["a"]}, "3": [7, False], "nested": [{"v": None}]}


@pytest.mark.parametrize("bad", [object(), Point, {1, 2}])
def test_json_safe_refuses_what_is_not_data(bad):
    """A class (even a dataclass), a set or an arbitrary object is a bug in the caller, not data."""
    with pytest.raises(TypeError, match="not JSON serializable"):
        provenance.json_safe(bad)


def test_dumps_and_write_json(tmp_path):
    assert provenance.dumps({"b": 1, "a": [math.nan]}) == '{\n  "b": 1,\n  "a": [\n    null\n  ]\n}'
    assert provenance.dumps({"b": 1, "a": 2}, sort_keys=True) == '{\n  "a": 2,\n  "b": 1\n}'
    path = provenance.write_json(tmp_path / "deep" / "er" / "x.json", {"b": 1, "a": np.float64(np.inf)}, sort_keys=True)
    assert path == tmp_path / "deep" / "er" / "x.json"
    assert path.read_text() == '{\n  "a": null,\n  "b": 1\n}'
    assert provenance.read_json(path) == {"a": None, "b": 1}


def test_read_json_strict_and_lenient(tmp_path):
    path = tmp_path / "old.json"
    path.write_text('{"x": Infinity, "y": NaN}')
    with pytest.raises(ValueError, match="Infinity"):
        provenance.read_json(path)
    got = provenance.read_json(path, strict=False)
    assert got["x"] == math.inf and math.isnan(got["y"])


def test_manifest_records_the_command_inputs_versions_and_git():
    m = provenance.manifest(["visloss", "compare"], quick=True, scenarios=[{"name": "x"}])
    assert list(m) == ["command", "quick", "scenarios", "versions", "git"]
    assert m["command"] == ["visloss", "compare"] and m["quick"] is True
    assert m["versions"]["numpy"] == np.__version__ and set(m["git"]) == {"commit", "dirty"}
    _strict(provenance.dumps(m))


def test_check_output_folder(tmp_path):
    assert provenance.check_output_folder(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # nothing is created by the check
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match=r"--out .*file: exists and is not a folder"):
        provenance.check_output_folder(tmp_path / "file")
    with pytest.raises(ValueError, match=r"--where .*file/sub: .*file is a file, not a folder"):
        provenance.check_output_folder(tmp_path / "file" / "sub", option="--where")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # the probe folder is gone too


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_check_output_folder_where_permissions_do_not_tell():
    """As root, /proc passes the permission test, and a run then failed after its work, naming no option."""
    with pytest.raises(ValueError, match=r"^--out /proc/visloss-x: cannot (write in|create a folder in) /proc"):
        provenance.check_output_folder(Path("/proc/visloss-x"))


def test_median_time_is_the_median_round():
    calls = []
    t = provenance.median_time(lambda: calls.append(1), repeat=7, rounds=3)
    assert len(calls) == 21 and 0 < t < 0.01


def test_estimation_errors_count_a_missing_true_depth_in_full():
    """A point behind the camera has no true depth (NaN in the log): its estimated depth is the error."""
    log = {"s": np.zeros((2, 2)), "s_est": np.array([[0.0, 3.0], [4.0, 0.0]]),
           "z": np.array([[np.nan], [2.0]]), "z_est": np.array([[1.5], [2.25]])}
    s_err, z_err = metrics.estimation_errors(log, 10.0)
    np.testing.assert_array_equal(s_err, [30.0, 40.0])
    np.testing.assert_array_equal(z_err, [1.5, 0.25])


def test_loss_windows_of_integer_visibility():
    assert metrics.loss_windows(np.array([[1, 1], [1, 0], [0, 0], [1, 1], [0, 1]])) == [(1, 2), (4, 1)]
