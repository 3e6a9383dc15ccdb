"""Seeded test cases for propagation: random states and inputs, and the singular inputs of eq. (6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: qdot = (v, omega, varpi) at and near each input where the printed eq. (6) is singular or degenerate.
SINGULAR_INPUTS: dict[str, tuple[float, float, float]] = {}
for _eps_name, _eps in (("", 0.0), (" + 1e-6", 1e-6), (" + 1e-9", 1e-9), (" + 1e-12", 1e-12)):
    SINGULAR_INPUTS[f"omega = 0{_eps_name}"] = (0.3, _eps, 0.2)
    SINGULAR_INPUTS[f"omega + varpi = 0{_eps_name}"] = (0.3, 0.4, -0.4 + _eps)
    SINGULAR_INPUTS[f"v = 0{_eps_name}"] = (_eps, 0.3, 0.1)
    SINGULAR_INPUTS[f"varpi = 0{_eps_name}"] = (0.3, 0.3, _eps)
    SINGULAR_INPUTS[f"all = 0{_eps_name}"] = (_eps, _eps, -_eps)
    SINGULAR_INPUTS[f"omega = varpi = 0{_eps_name}"] = (0.3, _eps, _eps)


@dataclass(frozen=True)
class Case:
    """One propagation problem: ``psi`` ``(3n,)``, ``qdot`` ``(3,)``, ``theta``, ``dt``."""

    label: str
    psi: np.ndarray
    qdot: np.ndarray
    theta: float
    dt: float


def random_state(rng: np.random.Generator, n: int) -> np.ndarray:
    """A landmark in front of the camera: features within the 60-degree field of view, depths 0.8-4 m."""
    s = rng.uniform(-0.55, 0.55, 2 * n)
    z = rng.uniform(0.8, 4.0, n)
    return np.concatenate([s, z])


def random_cases(seed: int, count: int, n: int = 9, dt: float = 0.05) -> list[Case]:
    """``count`` seeded random cases; velocities of a cart robot (|v| <= 0.5 m/s, rates <= 1 rad/s)."""
    rng = np.random.default_rng(seed)
    cases = []
    for k in range(count):
        qdot = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), rng.uniform(-1, 1)])
        cases.append(Case(f"random {k}", random_state(rng, n), qdot, float(rng.uniform(-1.2, 1.2)), dt))
    return cases


def singular_cases(seed: int, n: int = 9, dt: float = 0.05) -> list[Case]:
    """One case per entry of :data:`SINGULAR_INPUTS`, on seeded states."""
    rng = np.random.default_rng(seed)
    return [
        Case(label, random_state(rng, n), np.array(q), float(rng.uniform(-1.2, 1.2)), dt)
        for label, q in SINGULAR_INPUTS.items()
    ]


def relative_error(estimate, reference) -> float:
    """``max |estimate - reference| / max(1, max |reference|)``: absolute near 0, relative for large values."""
    estimate, reference = np.asarray(estimate), np.asarray(reference)
    return float(np.max(np.abs(estimate - reference)) / max(1.0, float(np.max(np.abs(reference)))))
