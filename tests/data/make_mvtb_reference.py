"""Write tests/data/mvtb_interaction.json and mvtb_ibvs.json: Corke's Machine Vision Toolbox's interaction
matrices for seeded inputs, and a run of its point IBVS simulation.

MVTB (``machinevision-toolbox-python``) pulls opencv-python and opencv-contrib-python, which clash with
the project's opencv-python-headless, so it is not a dependency: this script runs in a separate
environment that has it (``python tests/data/make_mvtb_reference.py``) and tests/robot/test_features.py
checks robot.features against the stored matrices.

Conventions, read from MVTB's source (``machinevisiontoolbox/Camera.py``):

- ``CentralCamera.visjac_p(uv, depth)`` takes pixel coordinates and returns ``K[:2, :2] @ L(x, y, z)``
  with ``(x, y) = K^-1 (u, v, 1)``. With ``CentralCamera(f=f, rho=1, pp=(0, 0))`` a pixel is
  ``(f x, f y)``, the project's ``(X, Y)``, and the matrix is the project's ``L`` in units of ``f``.
- ``CentralCamera.visjac_l(lines, plane)`` takes lines as columns ``(theta, rho)`` of
  ``u cos(theta) + v sin(theta) = rho`` in normalized coordinates (the camera's intrinsics are not
  used) and the plane ``(a, b, c, d)`` of ``a X + b Y + c Z + d = 0``; its rows are ``theta`` then
  ``rho``. The project's order is ``(rho, theta)``: the rows are swapped to compare.
- Both take the camera twist ``(v_x, v_y, v_z, omega_x, omega_y, omega_z)`` in the camera frame.
- ``IBVS.step`` computes ``v = -lambda pinv(J) e`` with ``e = uv - p*`` flattened point after point
  (``(u_1, v_1, u_2, v_2, ...)``, the project's layout) and moves the camera by one first-order step of
  unit time, ``pose = pose @ SE3.Delta(v)`` with ``SE3.Delta(v) = trnorm(I + [v]^)``; not the screw
  motion ``exp([v]^)``, from which it differs by ``O(|v|^2)`` a step. A closed loop that is to repeat
  MVTB's trajectory must take that same step.
"""

from __future__ import annotations

import json
from pathlib import Path

import machinevisiontoolbox
import numpy as np
from machinevisiontoolbox import CentralCamera

SEED = 20261221
OUT = Path(__file__).with_name("mvtb_interaction.json")
OUT_IBVS = Path(__file__).with_name("mvtb_ibvs.json")


def point_cases(rng, count: int = 12) -> list[dict]:
    cases = []
    for _ in range(count):
        f = float(rng.uniform(0.5, 3.0))
        n = int(rng.integers(1, 5))
        s = rng.uniform(-0.8, 0.8, size=(n, 2)) * f
        z = rng.uniform(0.3, 5.0, size=n)
        camera = CentralCamera(f=f, rho=1, pp=(0, 0))
        L = camera.visjac_p(s.T, z)
        cases.append({"f": f, "s": s.tolist(), "z": z.tolist(), "L": np.asarray(L).tolist()})
    return cases


def line_cases(rng, count: int = 12) -> list[dict]:
    cases = []
    for _ in range(count):
        theta = float(rng.uniform(-np.pi, np.pi))
        rho = float(rng.uniform(-1.0, 1.0))
        plane = rng.normal(size=4)
        plane[3] = np.sign(plane[3]) * (abs(plane[3]) + 0.2)  # away from the camera centre
        camera = CentralCamera(f=1.0, rho=1, pp=(0, 0))
        L = camera.visjac_l(np.array([[theta], [rho]]), plane)
        cases.append({"theta": theta, "rho": rho, "plane": plane.tolist(), "L_theta_rho": np.asarray(L).tolist()})
    return cases


def ibvs_run(steps: int = 40) -> dict:
    """MVTB's IBVS on four points, the camera ``CentralCamera(f=1, rho=1, pp=(0, 0))``, exact depths."""
    from machinevisiontoolbox import IBVS, mkgrid
    from spatialmath import SE3

    camera = CentralCamera(f=1.0, rho=1, pp=(0, 0))
    P = mkgrid(2, 0.5, pose=SE3.Tz(3))
    pose_0 = SE3.Trans(0.1, 0.05, -0.2) * SE3.Rz(0.3)
    ibvs = IBVS(camera, P=P, pose_0=pose_0, pose_d=SE3.Trans(0, 0, 0.5), lmbda=0.1, eterm=0.0, graphics=False)
    ibvs.run(steps)
    return {"f": 1.0, "lambda": 0.1, "points_world": np.asarray(P).T.tolist(), "pose_0": pose_0.A.tolist(),
            "p_star": np.asarray(ibvs.p_star).T.tolist(),
            "uv": [np.asarray(h.p).T.tolist() for h in ibvs.history],
            "velocity": [np.asarray(h.vel).tolist() for h in ibvs.history],
            "pose": [h.pose.A.tolist() for h in ibvs.history]}


def main() -> None:
    rng = np.random.default_rng(SEED)
    data = {"source": f"machinevision-toolbox-python {getattr(machinevisiontoolbox, '__version__', 'unknown')}",
            "seed": SEED, "points": point_cases(rng), "lines": line_cases(rng)}
    OUT.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {OUT}")
    OUT_IBVS.write_text(json.dumps({"source": data["source"], **ibvs_run()}) + "\n")
    print(f"wrote {OUT_IBVS}")


if __name__ == "__main__":
    main()
