"""Fixtures shared by the tests (helpers they import live in ``tests/helpers.py``), and which tests are ``slow``.

``slow`` is set here, by measured cost, not per file: a test whose setup and call took 2 s or more
(``pytest --durations=0`` on the 2-core VM, unloaded, 2026-12-21) is slow; ``-m "not slow"`` then runs
the rest in under 3 minutes (2 min 52 s measured; the slow set 4 min). CI runs both sets. A new test
that costs that much belongs in :data:`SLOW`.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import SEED


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(SEED)


#: test (its file and function, every parametrization) -> seconds measured (setup + call)
SLOW = {
    "test_robustness.py::test_every_json_the_studies_and_a_sweep_write_is_strict": 22.1,
    "test_cli.py::test_bench_quick": 15.5,
    "test_ekf.py::test_depth_study_command_reduced": 14.4,
    "test_compare.py::test_parallel_compare_is_bit_identical_to_serial": 12.9,
    "test_compare.py::test_compare_writes_everything": 8.6,
    "test_ekf.py::test_consistency_closed_loop_exp_like_reduced": 7.7,
    "test_compare.py::test_rerun_and_replay_are_bit_identical": 5.7,
    "test_kalman.py::test_ekf_rk4_closed_loop_errors_are_the_ekfs_plus_rk4s_step_error": 4.7,
    "test_sweep_report.py::test_the_report_reads_the_scenario_as_run": 5.1,
    "test_robustness.py::test_compare_reruns_reuse_stored_runs_and_give_the_same_summary": 4.6,
    "test_ekf.py::test_consistency_reduced_open_loop": 4.5,
    "test_ablation.py::test_the_ablation_study": 4.2,
    "test_closed_loop.py::test_cli_run_with_figures": 4.0,
    "test_sweep.py::test_sweep_equals_serial_runs": 4.1,
    "test_plugin_example.py::test_the_shared_estimator_suite_passes_on_the_plugin": 3.6,
    "test_cli.py::test_sensitivity_quick": 3.5,
    "test_jax.py::test_sensitivity_command": 2.9,
    "test_cli.py::test_run_writes_log_metrics_and_figures": 2.9,
    "test_stored_runs.py::test_workers_end_when_compare_is_killed": 2.6,
    "test_sweep.py::test_a_killed_worker_loses_nothing": 2.4,
    "test_image_loop.py::test_paper_sim_on_images_succeeds_without_collision": 2.4,
    "test_sweep_report.py::test_another_spec_in_the_same_folder_leaves_no_stale_report": 2.3,
    "test_compare.py::test_duration_and_sources_studies": 2.1,
    "test_compare.py::test_pdf_on_request": 2.1,
    "test_newcomer.py::test_bench_shows_each_row_as_it_is_measured": 2.1,
}


#: slow tests that check one rule, not a whole study: they still run against mutants (tests/mutation.py)
MUTANTS = {
    "test_sweep_report.py::test_the_report_reads_the_scenario_as_run",
    "test_sweep_report.py::test_another_spec_in_the_same_folder_leaves_no_stale_report",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        key = f"{item.path.name}::{item.originalname}"
        if key in SLOW:
            item.add_marker(pytest.mark.slow)
        if key in MUTANTS:
            item.add_marker(pytest.mark.mutants)
