"""Sensitivity of the reconstruction to every input, and the first-order error band without Monte Carlo.

Over a loss of ``m`` periods the estimator computes
``psi_m = rollout(psi_0, qdot_1..m, theta_1..m, T_1..m, (D_x, C_x, C_y, f))``
(:func:`estimators.exact_jax.rollout`, differentiated by ``jax.jacfwd``). The
exact flow is exact, so at zero error the rollout is the truth and, to first
order, the reconstruction error is ``e_k = sum_i J_{k,i} delta_i`` with ``J``
the Jacobian with respect to input ``i`` and ``delta_i`` its error:

- feature noise: the features at loss onset (``psi_0``'s ``s`` part);
- velocity noise: the encoder velocities of each period (white, ``Sigma_q``);
- velocity bias (encoder drift): the same offset on every period, ``J_b = sum_j J_{q_j}``;
- delay: a known input error ``delta q_j = -phi (q_j - q_{j-1})`` for a delay of
  ``phi`` periods (deterministic, not a covariance);
- period jitter: the actual period differs from the nominal one each period
  (white, ``sigma_T``); a wrong nominal ``T_s`` is ``J_T = sum_j J_{T_j}``;
- calibration: ``D_x``, ``C_x``, ``C_y``, ``f``.

The covariance of ``e_k`` is ``C_k = sum_i J_{k,i} Sigma_i J_{k,i}^T``; the
predicted spread of ``||s - s~||`` is ``sigma_k = sqrt(trace C_k^{ss})`` (the
RMS of the error's norm, in pixels). :func:`validate_against_monte_carlo`
compares it with a seeded Monte Carlo of the true error.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments import provenance
from experiments.sim import scenario as scenarios
from experiments.sim.open_loop import ErrorSources, Motion, loss_motion, reconstruct
from robot.landmark import join_psi, project
from robot.kinematics import move


@dataclass(frozen=True)
class Jacobians:
    """Derivatives of the reconstructed trajectory ``psi_1..m`` (``(m, 3n)``) with respect to each input."""

    psi: np.ndarray  # (m, 3n, 3n)   wrt psi_0
    qdot: np.ndarray  # (m, 3n, m, 3) wrt the velocity of each period
    dt: np.ndarray  # (m, 3n, m)    wrt the period assumed for each step
    calibration: np.ndarray  # (m, 3n, 4)  wrt (D_x, C_x, C_y, f)
    trajectory: np.ndarray  # (m, 3n) the reconstruction itself

    @property
    def bias(self) -> np.ndarray:
        """wrt one velocity offset on every period: ``(m, 3n, 3)``."""
        return self.qdot.sum(axis=2)

    @property
    def sample_period(self) -> np.ndarray:
        """wrt a wrong nominal period on every step: ``(m, 3n)``."""
        return self.dt.sum(axis=2)


def true_trajectory(scenario: scenarios.Scenario, motion: Motion):
    """Initial ``psi_0``, the pan angles at each period's start and the true ``psi_1..m`` (noise-free)."""
    pose, theta = motion.pose0.astype(float), float(motion.theta0)

    def psi_of(pose, theta):
        return join_psi(*project(scenario.scene.landmark.points, pose, theta, scenario.robot.geometry,
                                 scenario.robot.f))

    psi0, thetas, traj = psi_of(pose, theta), [], []
    for q in motion.qdot:
        thetas.append(theta)
        pose, theta = move(pose, theta, q, motion.T)
        theta = float(theta)
        traj.append(psi_of(pose, theta))
    return psi0, np.array(thetas), np.array(traj)


def jacobians(scenario: scenarios.Scenario, motion: Motion) -> Jacobians:
    """All sensitivities of the exact reconstruction over ``motion`` (JAX forward mode through the scan)."""
    from estimators.exact_jax import jax_modules, rollout

    jax, jnp = jax_modules()
    psi0, thetas, _ = true_trajectory(scenario, motion)
    g = scenario.robot.geometry
    m = motion.qdot.shape[0]
    with jax.enable_x64(True):
        args = (jnp.asarray(psi0), jnp.asarray(motion.qdot, dtype=float), jnp.asarray(thetas),
                jnp.full(m, motion.T), jnp.array([g.Dx, g.Cx, g.Cy, scenario.robot.f]))

        def f(psi0, qdots, thetas, dts, cal):
            return rollout(psi0, qdots, thetas, dts, (cal[0], cal[1], cal[2], cal[3]))

        traj = f(*args)
        jp, jq, jd, jc = jax.jacfwd(f, argnums=(0, 1, 3, 4))(*args)
        return Jacobians(np.asarray(jp), np.asarray(jq), np.asarray(jd), np.asarray(jc), np.asarray(traj))


def _sigma(J: np.ndarray, var: np.ndarray, n: int, px: float) -> np.ndarray:
    """``sqrt(trace C^{ss})`` per step for ``C = J diag(var) J^T``; ``J`` is ``(m, 3n, k)``."""
    Js = J[:, : 2 * n, :]
    return np.sqrt(np.einsum("mik,k->m", Js**2, var)) * px


def contributions(scenario: scenarios.Scenario, motion: Motion, J: Jacobians, sources: ErrorSources,
                  calibration_std=(0.01, 0.01, 0.01, 0.01)) -> dict[str, np.ndarray]:
    """Predicted ``||s - s~||`` (px) per step due to each source alone (module docstring)."""
    n = scenario.scene.landmark.n
    m = motion.qdot.shape[0]
    px = scenario.robot.pixels_per_unit
    enc = sources.encoders
    out = {}
    var_psi = np.concatenate([np.full(2 * n, (sources.feature_noise_px / px) ** 2), np.zeros(n)])
    out["feature noise"] = _sigma(J.psi, var_psi, n, px)
    var_q = np.tile(np.asarray(enc.velocity_noise_std, dtype=float) ** 2, m)
    out["velocity noise"] = _sigma(J.qdot.reshape(m, 3 * n, 3 * m), var_q, n, px)
    out["velocity bias"] = np.linalg.norm(np.einsum("mik,k->mi", J.bias[:, : 2 * n], np.asarray(enc.drift, dtype=float)), axis=1) * px
    phi = enc.delay_steps + enc.delay_fraction
    dq = np.diff(np.vstack([motion.qdot[:1], motion.qdot]), axis=0)
    # A delay of phi periods gives, to first order, the velocity of phi periods ago: delta q_j = -phi dq_j.
    delay = np.einsum("mijk,jk->mi", J.qdot[:, : 2 * n], -phi * dq)
    out["delay"] = np.linalg.norm(delay, axis=1) * px
    out["period jitter"] = _sigma(J.dt, np.full(m, sources.sample_period_jitter**2), n, px)
    for j, name in enumerate(("D_x", "C_x", "C_y")):
        out[f"{name} std {calibration_std[j] * 100:.0f} cm"] = np.linalg.norm(J.calibration[:, : 2 * n, j], axis=1) * calibration_std[j] * px
    out[f"f std {calibration_std[3] * 100:.0f} %"] = (np.linalg.norm(J.calibration[:, : 2 * n, 3], axis=1)
                                                     * calibration_std[3] * scenario.robot.f * px)
    return out


def predicted_sigma(scenario, motion, J: Jacobians, sources: ErrorSources) -> np.ndarray:
    """``sqrt(trace C^{ss})`` per step from the random sources (feature noise, velocity noise, jitter)."""
    c = contributions(scenario, motion, J, sources)
    return np.sqrt(c["feature noise"] ** 2 + c["velocity noise"] ** 2 + c["period jitter"] ** 2)


def validate_against_monte_carlo(scenario, motion: Motion, sources: ErrorSources, draws: int = 200, seed: int = 0):
    """Predicted against measured RMS of ``||s - s~||`` per step (``reconstruct`` with ``exact``)."""
    J = jacobians(scenario, motion)
    pred = predicted_sigma(scenario, motion, J, sources)
    s_err, _ = reconstruct(scenario, "exact", motion, sources, draws=draws, seed=seed)
    measured = np.sqrt(np.nanmean(s_err**2, axis=0))
    return pred, measured


def scenario_motion(scenario: scenarios.Scenario, max_steps: int = 300) -> Motion:
    """The scenario's own motion over its last loss window (from a closed-loop run with ``exact``)."""
    return loss_motion(scenario, max_steps)


def add_arguments(p) -> None:
    """``visloss sensitivity``'s arguments."""
    p.add_argument("--scenario", default="exp-like", help="built-in name or TOML file (default exp-like)")
    p.add_argument("--out", default=None, help="output folder (default results/sensitivity-<scenario>)")
    p.add_argument("--quick", action="store_true", help="a 100-step window instead of 300")


def main(args) -> int:
    from experiments.plots.studies import sensitivity_figure
    from experiments.plots.style import save_figure

    sc = scenarios.load(args.scenario)
    motion = scenario_motion(sc, 100 if args.quick else 300)
    J = jacobians(sc, motion)
    c = contributions(sc, motion, J, ErrorSources.of(sc))
    out = Path(args.out or f"results/sensitivity-{sc.run.name}")
    out.mkdir(parents=True, exist_ok=True)
    t = (np.arange(motion.qdot.shape[0]) + 1) * motion.T
    final = {k: float(v[-1]) for k, v in c.items()}
    ranking = sorted(final, key=final.get, reverse=True)
    rows = [{"source": k, "final_px": final[k], "rms_px": float(np.sqrt(np.mean(c[k] ** 2)))} for k in ranking]
    provenance.write_json(out / "sensitivity.json",
                          {"scenario": sc.run.name, "loss_steps": int(motion.qdot.shape[0]), "T_s": motion.T,
                           "ranking": rows, "t": t, "contributions_px": c})
    with open(out / "sensitivity.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t"] + list(c))
        w.writerows([[float(t[i])] + [float(c[k][i]) for k in c] for i in range(t.size)])
    save_figure(sensitivity_figure(t, c, sc.run.name), out, "sensitivity")
    for r in rows:
        print(f"{r['source']:<18} after {t[-1]:5.1f} s: {r['final_px']:10.4g} px   rms {r['rms_px']:10.4g} px")
    print(f"wrote {out}/")
    return 0
