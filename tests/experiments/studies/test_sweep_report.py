"""`visloss sweep report`: the aggregate recomputed here with plain loops over the cell files, the figures
from the cells, partial and stale reports refused."""

from __future__ import annotations

import json
import statistics

import numpy as np
import pytest

pytest.importorskip("distributed")
import pandas as pd  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from experiments import provenance
from experiments.plots.style import estimator_color
from experiments.sim import scenario as scenarios
from experiments.studies import sweep
from tests.experiments.studies.sweep_support import (
    FAKE, GRID_PARAMS, ONE, SPEC, alter_one_float, assert_same_aggregate, cli, copy_of, expected_aggregate,
    fake_values, numbers, percentile, read_aggregate, read_cells, write_fake_sweep,
)


# --- the report, recomputed from the cell files ------------------------------------------------------


def test_the_report_recomputed_from_the_cells(done, tmp_path, figures):
    out = copy_of(done, tmp_path)
    paths = sweep.report(out)
    assert paths[:2] == [out / "aggregate.csv", out / "table.csv"]
    stems = ["sweep_loss_duration_s", "sweep_camera_feature_noise_px", "sweep_failures_0_length_steps",
             "sweep_failures_0_start_step"]
    assert paths[2:] == [out / f"{s}.{e}" for s in stems for e in ("png", "pdf")] and list(figures.figs) == stems
    expected = expected_aggregate(out, GRID_PARAMS)
    assert len(expected) == 4 and {v["runs"] for v in expected.values()} == {3}  # two cells (2 + 1 seeds) a group
    assert_same_aggregate(read_aggregate(out, GRID_PARAMS), expected)
    import pandas as pd

    order = sorted((r["estimator"], r["cell"], r["seed"]) for r in read_cells(out))
    assert list(pd.read_csv(out / "table.csv")[["estimator", "cell", "seed"]].itertuples(index=False, name=None)) == order
    fig = figures.figs["sweep_camera_feature_noise_px"]
    for est in ("euler", "exact"):
        x, y, *_ = fig["lines"][est]
        assert x == [0.5, 1.0]
        assert y == pytest.approx([max(expected[(est, n, 10.0, 5.0)]["median_rms_s_error_px"], 1e-16) for n in x], rel=1e-12)


def test_the_figures_show_the_cells(tmp_path, figures):
    write_fake_sweep(tmp_path, FAKE, fake_values)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing to warn about (matplotlib warns of contradictory arguments)
        sweep.report(tmp_path)
    assert list(figures.figs) == ["sweep_loss_duration_s", "sweep_camera_feature_noise_px"]
    # against the occlusion duration, one line per estimator and noise level (pooled, they made one band
    # from round-off to pixels); against the noise, one per estimator
    by_level = [f"{e}, feature_noise_px = {n}" for e in ("euler", "exact") for n in ("0.5", "1")]
    for stem, fig in figures.figs.items():
        loss_axis = stem == "sweep_loss_duration_s"
        assert fig["size"] == (11.0, 4.8) and fig["yscale"] == ("log", "linear") and fig["ylim2"] == (-0.05, 1.05)
        assert fig["side_by_side"] and fig["success_style"] == ({("o", "-"), ("o", "--")} if loss_axis else {("o", "-")})
        xlabel = "occlusion duration [s]" if loss_axis else "camera.feature_noise_px"
        assert fig["labels"] == (xlabel, "RMS ||s - s~|| in the loss [px] (median, 5-95 %)", xlabel, "success rate")
        assert fig["legend"] == ((by_level if loss_axis else ["euler", "exact"]), 8.0)
        assert fig["grid"] == [(True, True, 0.3), (True, True, 0.3)]
        for label, (x, y, color, marker, style) in fig["lines"].items():
            assert (marker, style) == ("o", "--" if label.endswith("= 1") else "-")
            assert color == estimator_color(label.split(",")[0])  # each estimator its colour in every figure
        assert len(fig["bands"]) == (4 if loss_axis else 2)
        for (verts, face, alpha), (x, y, color, *_) in zip(fig["bands"], fig["lines"].values()):
            import matplotlib.colors as mc

            assert face[:3] == pytest.approx(mc.to_rgb(color)) and alpha == 0.15
    noise = figures.figs["sweep_camera_feature_noise_px"]
    assert noise["lines"]["exact"][:2] == ([0.5, 1.0], [1e-16, 1e-16])  # zero error, floored for the log axis
    x, y = noise["lines"]["euler"][:2]
    assert x == [0.5, 1.0] and y == pytest.approx([0.5 * 3.0, 1.0 * 3.0])  # median of 1, 2, 4, 8 (NaN left out)
    assert noise["success"] == {"euler": ([0.5, 1.0], [0.4, 0.4]), "exact": ([0.5, 1.0], [1.0, 1.0])}
    verts = figures.figs["sweep_camera_feature_noise_px"]["bands"][0][0]  # euler: 5 % and 95 % of 1, 2, 4, 8
    lo, hi = [percentile([1, 2, 4, 8], 5) * n for n in (0.5, 1.0)], [percentile([1, 2, 4, 8], 95) * n for n in (0.5, 1.0)]
    assert set(map(tuple, np.round(verts, 12))) == {(x, round(v, 12)) for x, v in
                                                     [(0.5, lo[0]), (1.0, lo[1]), (0.5, hi[0]), (1.0, hi[1])]}
    verts = figures.figs["sweep_camera_feature_noise_px"]["bands"][1][0]  # exact: all zero, floored like the line
    assert set(map(tuple, verts)) == {(0.5, 1e-16), (1.0, 1e-16)}
    loss = figures.figs["sweep_loss_duration_s"]
    for noise, label in ((0.5, by_level[0]), (1.0, by_level[1])):
        x, y = loss["lines"][label][:2]
        assert x == [0.25, 0.5]  # two bins, not three
        assert y == pytest.approx([noise * statistics.median([1.0, 2.0]), noise * statistics.median([4.0, 8.0])])
        assert loss["success"][label] == ([0.25, 0.5], [1.0, 0.0])


def test_the_report_of_explicit_cells_keeps_the_missing_values(tmp_path, figures):
    the_spec = {"name": "cells", "scenario": "paper-sim", "estimators": ["exact"], "seeds": 2,
                "cells": [{"failures.0.length_steps": 12}, {"camera.feature_noise_px": 1.0}]}
    write_fake_sweep(tmp_path, the_spec, lambda c, s: {"rms_s_error_px": 1.0 + s + len(c.overrides[0][0]),
                                                        "max_s_error_px": float(s)})
    sweep.report(tmp_path)
    params = ["camera.feature_noise_px", "failures.0.length_steps"]  # sorted, from every cell
    expected = expected_aggregate(tmp_path, params)
    assert set(expected) == {("exact", 1.0, "nan"), ("exact", "nan", 12.0)}
    assert_same_aggregate(read_aggregate(tmp_path, params), expected)
    assert list(figures.figs) == ["sweep_loss_duration_s", "sweep_camera_feature_noise_px", "sweep_failures_0_length_steps"]


def test_the_report_of_a_sweep_without_parameters(tmp_path, figures):
    the_spec = {"name": "plain", "scenario": "paper-sim", "estimators": ["exact", "euler"], "seeds": 3}
    write_fake_sweep(tmp_path, the_spec, lambda c, s: {"rms_s_error_px": float(s), "success": s == 0})
    assert not (tmp_path / "table.csv").exists()
    sweep.report(tmp_path)
    import csv

    with open(tmp_path / "table.csv") as fh:  # the report writes the table too: the runs, no index column
        table = list(csv.DictReader(fh))
    rows = read_cells(tmp_path)
    assert list(table[0]) == list(rows[0])
    assert [(r["estimator"], r["cell"], int(r["seed"])) for r in table] == sorted(
        (r["estimator"], r["cell"], r["seed"]) for r in rows)
    assert_same_aggregate(read_aggregate(tmp_path, []), expected_aggregate(tmp_path, []))
    assert list(figures.figs) == ["sweep_loss_duration_s"]


def test_an_altered_but_readable_cell_is_found_and_recomputed(done, tmp_path, client, capsys):
    out = copy_of(done, tmp_path)
    victim = sweep.plan(SPEC)[2]
    original = read_cells(done[0])
    alter_one_float(out / "cells" / f"{victim.key}.parquet")
    assert pq.read_table(out / "cells" / f"{victim.key}.parquet").num_rows == len(victim.seeds)  # still reads back
    assert sweep.cell_status(out, victim) == "checksum"
    with pytest.raises(sweep.SweepError, match=rf"^1 of 8 cells in .* fail their check: {victim.key} \(its data do "
                                               r"not match its checksum\); rerun the sweep .* --allow-partial"):
        sweep.report(out)
    stats = sweep.run_sweep(SPEC, out, client=client, progress=False)
    assert (stats.skipped, stats.computed) == (7, 1) and stats.repaired == ((victim.key, "checksum"),)
    assert sweep.cell_is_complete(out, victim)
    assert [numbers(r) for r in read_cells(out)] == [numbers(r) for r in original]  # recomputed: the same numbers


def test_a_partial_report_never_replaces_the_complete_one(done, tmp_path, figures):
    out = copy_of(done, tmp_path)
    sweep.report(out)
    complete = {name: (out / name).read_bytes() for name in ("table.csv", "aggregate.csv")}
    cells = sweep.plan(SPEC)
    (out / "cells" / f"{cells[0].key}.parquet").unlink()
    alter_one_float(out / "cells" / f"{cells[3].key}.parquet")
    with pytest.raises(sweep.SweepError, match=rf"^2 of 8 cells .*: {cells[0].key} \(no file\); {cells[3].key} "):
        sweep.report(out)
    paths = sweep.report(out, allow_partial=True)
    assert paths[:2] == [out / "partial" / "aggregate.csv", out / "partial" / "table.csv"]
    assert all(p.parent == out / "partial" for p in paths)
    assert {name: (out / name).read_bytes() for name in complete} == complete  # untouched
    import pandas as pd

    partial = pd.read_csv(out / "partial" / "table.csv")
    assert set(partial["cell"]) == {c.key for c in cells[1:] if c is not cells[3]}
    assert len(partial) == sum(len(c.seeds) for c in cells) - len(cells[0].seeds) - len(cells[3].seeds)


def test_the_command_line_report_refuses_a_partial_sweep(done, tmp_path, capsys):
    from experiments import cli as visloss_cli

    out = copy_of(done, tmp_path)
    victim = sweep.plan(SPEC)[1]
    (out / "cells" / f"{victim.key}.parquet").unlink()
    assert visloss_cli.main(["sweep", "report", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("visloss: error: 1 of 8 cells") and victim.key in err and len(err.splitlines()) == 1
    assert visloss_cli.main(["sweep", "report", str(out), "--allow-partial"]) == 0
    printed = capsys.readouterr().out
    assert f"a partial report (some cells missing or failing their check): written to {out}/partial/" in printed
    assert (out / "partial" / "table.csv").is_file()


def test_runs_cut_short_are_counted_and_said():
    import pandas as pd

    df = pd.DataFrame({"success": [True, False, False, False], "steps": [90, 100, 99, 100], "max_steps": [100] * 4})
    assert sweep.cut_short(df) == 2  # a failure before max_steps is the run's own
    assert sweep.cut_short(df.drop(columns="max_steps")) == 0


def test_the_report_says_when_runs_were_cut_short(tmp_path, figures, capsys):
    the_spec = {"name": "short", "scenario": "paper-sim", "estimators": ["exact"], "seeds": 2, "max_steps": 30}
    write_fake_sweep(tmp_path, the_spec, lambda c, s: {"steps": 30, "max_steps": 30, "success": False})
    assert sweep.main(cli("report", str(tmp_path))) == 0
    assert "note: 2 runs stopped at max_steps before reaching the goal (success = False)" in capsys.readouterr().out
    assert figures.figs["sweep_loss_duration_s"]["texts"] == ["2 of 2 runs stopped at max_steps\nbefore reaching the goal"]


def test_a_report_needs_cells(tmp_path):
    (tmp_path / "spec.json").write_text(json.dumps(SPEC))
    with pytest.raises(sweep.SweepError, match="no finished cells"):
        sweep.report(tmp_path)


def test_the_report_reads_the_scenario_as_run(tmp_path, client):
    """The spec names a scenario file; editing (or moving) it after the sweep made the report plan other cells
    and answer "no finished cells". The sweep keeps the scenario as run (scenario.json) and reports from it."""
    src = tmp_path / "mine.toml"
    src.write_text((scenarios.SCENARIO_DIR / "paper-sim.toml").read_text())
    mine = {**ONE, "scenario": str(src)}
    out = tmp_path / "out"
    sweep.run_sweep(mine, out, client=client, progress=False)
    first = pd.read_csv(sweep.report(out)[1])
    src.write_text(src.read_text().replace("seed = 0", "seed = 5"))  # another scenario now
    assert sweep.plan(mine)[0].key != sweep.plan(mine, provenance.read_json(out / "scenario.json"))[0].key
    again = pd.read_csv(sweep.report(out)[1])
    pd.testing.assert_frame_equal(first, again)
    src.unlink()  # moved away
    pd.testing.assert_frame_equal(first, pd.read_csv(sweep.report(out)[1]))


def test_another_spec_in_the_same_folder_leaves_no_stale_report(done, tmp_path, client):
    """SPEC's report (its figures, tables and a partial/ folder) in the folder, then ONE into it: only ONE's
    files remain, and SPEC's cells stay on disk (keyed by content, so a rerun of SPEC finds them)."""
    out = copy_of(done, tmp_path)
    sweep.report(out)
    (out / "partial").mkdir()
    assert (out / "sweep_camera_feature_noise_px.png").is_file() and (out / "aggregate.csv").is_file()
    cells_before = sorted(p.name for p in (out / "cells").iterdir())
    sweep.run_sweep(ONE, out, client=client, progress=False, max_cells=0)  # nothing run yet: no table of ONE's
    assert not list(out.glob("sweep_*")) and not (out / "aggregate.csv").exists() and not (out / "partial").exists()
    assert not (out / "table.csv").exists()
    sweep.run_sweep(ONE, out, client=client, progress=False)
    assert set(cells_before) <= {p.name for p in (out / "cells").iterdir()}
    assert len(pd.read_csv(out / "table.csv")) == 1  # ONE's one run
    stats = sweep.run_sweep(SPEC, out, client=client, progress=False)
    assert stats.computed == 0 and stats.skipped == stats.cells
