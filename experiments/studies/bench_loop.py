"""The closed-loop section of ``visloss bench`` (alone: ``visloss bench --loop-only``): a whole closed-loop
process against the integrations a user would otherwise pay for.

(a) 1000 one-period ``solve_ivp`` DOP853 integrations of eq. (5) (n = 9, rtol = atol = 1e-10, the
    numpy right-hand side :func:`robot.interaction.psi_dot` of the ``scipy`` estimator);
(b) a whole ``visloss run paper-sim --estimator exact --no-figures`` process (start-up, imports, the
    closed loop and writing the log), in a subprocess;
(c) one ``exact`` propagate at n = 9, per call, against one DOP853 period of (a); (d) the same for
    ``exact-numba`` where numba is installed (``visloss[fast]``).

Targets: (b) <= (a), i.e. a closed-loop process costs at most 1000 DOP853 periods; (c) <= 4 us and
>= 100x faster than one DOP853 period. On a shared machine the absolute times move with the load:
the ratios, measured in one run, are what to compare. Min and median of the rounds are given; every
time is taken by :func:`experiments.provenance.round_times`.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from experiments import provenance

N_POINTS = 9
DT = 0.05
QDOT = np.array([0.3, 0.4, -0.2])
THETA = 0.3


def _case() -> np.ndarray:
    from experiments.studies.cases import random_state

    return random_state(np.random.default_rng(0), N_POINTS)


def time_dop853(psi: np.ndarray, count: int = 1000, rounds: int = 3) -> list[float]:
    """Seconds for ``count`` one-period DOP853 integrations, per round."""
    from scipy.integrate import solve_ivp

    from robot.geometry import PAPER_SIM_GEOMETRY
    from robot.interaction import psi_dot

    def rhs(t, y):
        return psi_dot(y, QDOT, THETA + QDOT[2] * t, PAPER_SIM_GEOMETRY, 1.0)

    def once():
        solve_ivp(rhs, (0.0, DT), psi, method="DOP853", rtol=1e-10, atol=1e-10)

    return [t * count for t in provenance.round_times(once, count, rounds)]


def time_process(rounds: int = 5, scenario: str = "paper-sim", estimator: str = "exact") -> list[float]:
    """Wall seconds of whole ``visloss run SCENARIO --estimator ESTIMATOR --no-figures`` processes."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "experiments.cli", "run", scenario, "--estimator", estimator, "--no-figures",
               "--out", str(Path(tmp) / "run")]
        return provenance.round_times(lambda: subprocess.run(cmd, check=True, capture_output=True), 1, rounds)


def time_exact_single(psi: np.ndarray, calls: int = 5000, rounds: int = 9, name: str = "exact") -> list[float]:
    """Seconds per ``name`` propagate of one sample, per round of ``calls`` calls."""
    import estimators

    est = estimators.create(name)
    est.propagate(psi, QDOT, THETA, DT)  # a compiled path loads on its first call
    return provenance.round_times(lambda: est.propagate(psi, QDOT, THETA, DT), calls, rounds)


def run(process_rounds: int = 5) -> dict:
    psi = _case()
    ivp = time_dop853(psi)
    proc = time_process(process_rounds)
    single = time_exact_single(psi)
    import estimators

    compiled = time_exact_single(psi, name="exact-numba") if "exact-numba" in estimators.names() else None
    ivp_again = time_dop853(psi)  # the load drifts: DOP853 before and after, all rounds kept
    ivp += ivp_again
    return {"dop853_1000_s": ivp, "process_s": proc, "exact_single_s": single, "exact_numba_single_s": compiled}


def report(r: dict) -> str:
    def mm(v):
        return min(v), statistics.median(v)

    ivp, proc, single = mm(r["dop853_1000_s"]), mm(r["process_s"]), mm(r["exact_single_s"])
    period = (ivp[0] / 1000, ivp[1] / 1000)
    lines = [
        f"n = {N_POINTS} points, dt = {DT} s; min / median of the rounds",
        f"(a) 1000 DOP853 periods (rtol 1e-10):      {ivp[0]:.3f} / {ivp[1]:.3f} s  "
        f"(one period {period[0] * 1e6:.0f} / {period[1] * 1e6:.0f} us)",
        f"(b) visloss run paper-sim --estimator exact: {proc[0]:.3f} / {proc[1]:.3f} s",
        f"(c) exact propagate, one sample:           {single[0] * 1e6:.2f} / {single[1] * 1e6:.2f} us (Python floats)",
    ]
    compiled = mm(r["exact_numba_single_s"]) if r.get("exact_numba_single_s") else None
    if compiled:
        lines.append(f"(d) exact-numba propagate, one sample:     {compiled[0] * 1e6:.2f} / {compiled[1] * 1e6:.2f} us (compiled)")
    lines += [
        "targets:",
        f"  1. process / 1000 DOP853 <= 1:            {proc[0] / ivp[0]:.2f} / {proc[1] / ivp[1]:.2f}",
        f"  4. exact single <= 4 us:                  {single[0] * 1e6:.2f} / {single[1] * 1e6:.2f} us",
        f"  4. DOP853 period / exact single >= 100:   {period[0] / single[0]:.0f} / {period[1] / single[1]:.0f}",
    ]
    if compiled:
        lines += [f"  4. exact-numba single <= 4 us:            {compiled[0] * 1e6:.2f} / {compiled[1] * 1e6:.2f} us",
                  f"  4. DOP853 period / exact-numba >= 100:    {period[0] / compiled[0]:.0f} / {period[1] / compiled[1]:.0f}"]
    return "\n".join(lines)
