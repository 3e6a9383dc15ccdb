"""CasADi's CVODES integrator on eq. (5): an independent high-accuracy reference.

CVODES with its defaults (BDF, Newton) is *less* accurate here than its
tolerances suggest (about 4e-7 at rtol 1e-10, ``shared/notes/library-notes.md``);
Adams with functional iteration at rtol = atol = 1e-12 reaches about 1e-10
against the closed form and is what this estimator uses. The symbolic
right-hand side is eq. (4) written afresh in CasADi (it shares no code with
:mod:`robot.interaction`), time is scaled to ``[0, 1]`` so that one
integrator serves every ``dt``, and integrators are built once per number
of points and reused.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from functools import lru_cache

import numpy as np

from estimators._checks import raise_if_depth_crossing
from estimators.base import Estimator
from robot.geometry import screw_components
from robot.interaction import point_rates


@lru_cache(maxsize=None)
def _integrator(n: int, Dx: float, Cx: float, Cy: float, f: float, rtol: float, atol: float):
    import casadi as ca

    psi = ca.SX.sym("psi", 3 * n)
    theta = ca.SX.sym("theta")
    par = ca.SX.sym("p", 4)  # v, omega, varpi, dt
    v, w, p, dt = par[0], par[1], par[2], par[3]
    Vy, Vz, Wx = screw_components(v, w, p, theta, Dx, Cx, Cy, ca.sin, ca.cos)
    X, Y, z = psi[0 : 2 * n : 2], psi[1 : 2 * n : 2], psi[2 * n :]
    dX, dY, dz = point_rates(X, Y, z, Vy, Vz, Wx, f)
    rhs = ca.SX.zeros(3 * n + 1)
    rhs[0 : 2 * n : 2] = dX
    rhs[1 : 2 * n : 2] = dY
    rhs[2 * n : 3 * n] = dz
    rhs[3 * n] = p
    dae = {"x": ca.vertcat(psi, theta), "p": par, "ode": dt * rhs}
    opts = {
        "abstol": atol,
        "reltol": rtol,
        "linear_multistep_method": "adams",
        "nonlinear_solver_iteration": "functional",
        # A point reaching the camera plane makes eq. (4) blow up: fail fast and quietly, then diagnose.
        "max_num_steps": 20000,
        "show_eval_warnings": False,
    }
    return ca.integrator("visloss_cvodes", "cvodes", dae, 0.0, 1.0, opts)


@contextlib.contextmanager
def native_output_captured():
    """Collect what the solver prints: CasADi sends CVODES's warnings through Python's ``sys.stdout`` and
    ``sys.stderr``, and C code may write to file descriptors 1 and 2 directly; both are caught. Yields a
    list that holds the captured lines afterwards."""
    lines: list[str] = []
    text = io.StringIO()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, ValueError, OSError):
            stream.flush()
    with tempfile.TemporaryFile(mode="w+b") as sink:
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
                yield lines
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            lines.extend(text.getvalue().splitlines() + sink.read().decode(errors="replace").splitlines())


class CasadiEstimator(Estimator):
    """CVODES (Adams, functional iteration) through CasADi; tolerances default to 1e-12."""

    name = "casadi"
    order = None
    exact = False
    batched = True

    def __init__(self, geometry=None, *, rtol: float = 1e-12, atol: float = 1e-12, **kwargs):
        super().__init__(geometry, **kwargs)
        for key, value in (("rtol", rtol), ("atol", atol)):
            if not (np.isfinite(value) and 0 < value <= 1e-10):
                raise ValueError(f"{key} must be in (0, 1e-10] for a reference integrator, got {key} = {value!r}")
        self.rtol, self.atol = float(rtol), float(atol)

    def _propagate(self, psi, qdot, theta, dt):
        B, n3 = psi.shape
        g = self.geometry
        F = _integrator(n3 // 3, g.Dx, g.Cx, g.Cy, self.f, self.rtol, self.atol)
        x0 = np.concatenate([psi, np.broadcast_to(theta, (B,))[:, None]], axis=1)
        par = np.concatenate([np.broadcast_to(qdot, (B, 3)), np.broadcast_to(dt, (B,))[:, None]], axis=1)
        # CasADi evaluates column-wise: one call for the whole batch.
        try:
            with native_output_captured() as said:
                xf = F(x0=x0.T, p=par.T)["xf"]
        except RuntimeError as exc:
            solver = f"; CVODES: {said[-1].strip()}" if said else ""
            raise_if_depth_crossing(psi, qdot, theta, dt, g, self.f, RuntimeError(f"{exc}{solver}"))
        return np.asarray(xf).T[:, :n3].copy()
