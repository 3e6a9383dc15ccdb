"""Jacobians of a flow by central differences, for the filters' linearization of a flow without analytic ones.

``flow_map(psi, qdot, theta, dt)`` is the flow on validated batches (``(B, 3n)``, ``(B, 3)``, ``(B,)``,
``(B,)``): an estimator's ``propagate``, or a flow's unchecked map (``exact``'s input Jacobians are taken
at velocities and periods a step away from the state's, where its depth check may no longer clear it).
"""

from __future__ import annotations

import numpy as np

from estimators._checks import check_inputs

#: Central-difference steps for G (velocity units) and g_T (seconds), and the relative step for F.
H_QDOT = 1e-6
H_DT = 1e-7
H_PSI = 1e-6


def one_sample(psi, qdot, theta, dt):
    """The checked arguments of a Jacobian, ``psi`` ``(1, 3n)`` etc.: one sample only, else a ``ValueError``."""
    psi2, qdot2, theta2, dt2, single = check_inputs(psi, qdot, theta, dt)
    if not single:
        raise ValueError(f"psi must have shape (3n,) for a Jacobian, got shape {np.shape(psi)}")
    return psi2, qdot2, theta2, dt2


def central_state_jacobian(flow_map, psi, qdot, theta, dt) -> np.ndarray:
    """``F = d Phi / d psi`` ``(3n, 3n)`` by central differences, the ``6n`` samples in one call; steps
    ``H_PSI max(1, |psi_j|)`` (truncation ~``h^2``, rounding ~``eps / h``: both near 1e-10 relative)."""
    psi2, qdot2, theta2, dt2 = one_sample(psi, qdot, theta, dt)
    p, m = psi2[0], psi2.shape[1]
    h = H_PSI * np.maximum(1.0, np.abs(p))
    samples = p + np.concatenate([np.diag(h), -np.diag(h)])
    out = flow_map(samples, np.repeat(qdot2, 2 * m, axis=0), np.broadcast_to(theta2, (2 * m,)),
                   np.broadcast_to(dt2, (2 * m,)))
    return ((out[:m] - out[m:]) / (2.0 * h)[:, None]).T  # row j of the differences: d Phi / d psi_j


def central_input_jacobians(flow_map, psi, qdot, theta, dt) -> tuple[np.ndarray, np.ndarray]:
    """``G = d Phi / d qdot`` ``(3n, 3)`` and ``g_T = d Phi / d T`` ``(3n,)`` by central differences in one call
    of 8 samples (steps ``H_QDOT`` and ``min(H_DT, T / 2)``)."""
    psi2, qdot2, theta2, dt2 = one_sample(psi, qdot, theta, dt)
    q0, T = qdot2[0], float(dt2[0])
    hT = min(H_DT, 0.5 * T)
    steps = np.zeros((8, 3))
    steps[[0, 2, 4], [0, 1, 2]] = H_QDOT
    steps[[1, 3, 5], [0, 1, 2]] = -H_QDOT
    qs = q0 + steps
    dts = np.full(8, T)
    dts[6], dts[7] = T + hT, T - hT
    out = flow_map(np.repeat(psi2, 8, axis=0), qs, np.broadcast_to(theta2, (8,)), dts)
    G = ((out[0:6:2] - out[1:6:2]) / (2 * H_QDOT)).T
    gT = (out[6] - out[7]) / (2 * hT)
    return G, gT
