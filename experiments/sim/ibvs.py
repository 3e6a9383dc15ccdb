"""Classical point IBVS through total image loss, for the free-flying camera or an eye-in-hand arm.

The controller is the classical one (Chaumette & Hutchinson, *Visual servo control I*, IEEE RAM 2006,
eq. (4)-(5)): with ``n >= 3`` image points ``s`` (units of ``f``, point after point) and the goal image ``s*``,

    v = -lambda pinv(L(s, z)) (s - s*),

``L`` the ``2n x 6`` point interaction matrix (:meth:`robot.features.Points.interaction`) at the current
depths ``z`` (``depth="current"``, the default) or at the goal's depths ``z*`` (``depth="desired"``).
The camera's twist ``v`` is held over each period ``dt``; the free camera's input is that twist, an arm's
the joint rates ``pinv(J(q)) v`` (not clipped to the joint limits).

While the image is visible the controller uses the measured features and their true depths. During a
loss window ``(start_step, length)`` it uses the estimator's reconstruction instead, propagated period
after period with the applied input: ``psi_k = estimator.propagate(psi_{k-1}, u_{k-1}, q_{k-1}, dt)``
(``hold-last`` keeps the last measured features). The true camera moves by the exact screw motion of the
held twist (:func:`robot.platforms.rigid_motion.pose_step`), an arm by its forward kinematics at
``q + u dt``, or (``motion="mvtb"``, free camera only) by Machine Vision Toolbox's first-order step
``pose @ SE3.Delta(v dt)``, with which the run without loss is MVTB's ``IBVS`` run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import estimators
from robot.features import Points
from robot.platforms import create as create_platform
from robot.platforms.rigid_motion import mvtb_delta, pose_step

DEPTHS = ("current", "desired")
MOTIONS = ("exact", "mvtb")


def _homogeneous(name: str, value) -> np.ndarray:
    T = np.asarray(value, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all() or not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0)):
        raise ValueError(f"{name} must be a finite 4x4 homogeneous transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
        raise ValueError(f"{name}'s rotation (its upper-left 3x3 block) must be orthonormal with det +1")
    return T


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {name} = {value!r}")
    return float(value)


def _windows(windows, steps: int) -> tuple[tuple[int, int], ...]:
    out = []
    for w in windows:
        if (not isinstance(w, (tuple, list)) or len(w) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, np.integer)) for x in w)):
            raise ValueError(f"loss must hold (start_step, length) pairs of integers, got loss entry {w!r}")
        start, length = int(w[0]), int(w[1])
        if start < 1 or length < 1 or start + length > steps:
            raise ValueError(f"loss window (start_step, length) = ({start}, {length}) must have start_step >= 1 "
                             f"(the first image is seen), length >= 1 and start_step + length <= steps = {steps}")
        out.append((start, length))
    return tuple(out)


def camera_features(points_world: np.ndarray, pose: np.ndarray, f: float) -> tuple[np.ndarray, np.ndarray]:
    """``(s (n, 2), z (n, 1))`` of world points seen from the camera at ``pose`` (camera to world)."""
    inv = np.linalg.inv(pose)
    return Points.from_camera_points(points_world @ inv[:3, :3].T + inv[:3, 3], f)


@dataclass(frozen=True)
class IbvsTask:
    """One IBVS task: ``points`` in the world ``(n, 3)``, the camera's start pose ``pose_0`` (camera to world,
    4x4), the goal as ``goal_pose`` or as the goal image ``s_star`` ``(n, 2)`` (one of them; ``depth="desired"``
    needs ``goal_pose``), ``gain`` lambda, period ``dt`` (s), ``steps`` periods, ``loss`` windows
    ``(start_step, length)`` (steps ``start_step .. start_step + length - 1`` unseen), ``tolerance`` on
    ``max |s - s*|`` for success, focal length ``f``, ``depth`` in :data:`DEPTHS`, ``motion`` in :data:`MOTIONS`."""

    points: object
    pose_0: object
    goal_pose: object = None
    s_star: object = None
    gain: float = 0.1
    dt: float = 1.0
    steps: int = 100
    loss: tuple = ()
    tolerance: float = 1e-3
    f: float = 1.0
    depth: str = "current"
    motion: str = "exact"

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 3 or not np.isfinite(pts).all():
            raise ValueError(f"points must be a finite (n, 3) array with n >= 3, got shape {pts.shape}")
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "pose_0", _homogeneous("pose_0", self.pose_0))
        for name in ("gain", "dt", "tolerance", "f"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if isinstance(self.steps, bool) or not isinstance(self.steps, (int, np.integer)) or self.steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got steps = {self.steps!r}")
        object.__setattr__(self, "loss", _windows(self.loss, int(self.steps)))
        if self.depth not in DEPTHS:
            raise ValueError(f"depth must be one of {', '.join(DEPTHS)}, got depth = {self.depth!r}")
        if self.motion not in MOTIONS:
            raise ValueError(f"motion must be one of {', '.join(MOTIONS)}, got motion = {self.motion!r}")
        self._check_goal(pts)

    def _check_goal(self, pts: np.ndarray) -> None:
        if (self.goal_pose is None) == (self.s_star is None):
            raise ValueError("give exactly one of goal_pose and s_star")
        if self.goal_pose is not None:
            object.__setattr__(self, "goal_pose", _homogeneous("goal_pose", self.goal_pose))
            z = camera_features(pts, self.goal_pose, self.f)[1]
            if not (z > 0).all():
                raise ValueError("goal_pose must see every point in front of the camera (depth > 0)")
            return
        if self.depth == "desired":
            raise ValueError("depth = 'desired' needs goal_pose (the goal's depths), got s_star only")
        s_star = np.asarray(self.s_star, dtype=float)
        if s_star.shape != (pts.shape[0], 2) or not np.isfinite(s_star).all():
            raise ValueError(f"s_star must be a finite ({pts.shape[0]}, 2) array, got shape {s_star.shape}")
        object.__setattr__(self, "s_star", s_star)

    def goal(self) -> tuple[np.ndarray, np.ndarray | None]:
        """``(s*, z*)``: the goal image and, with ``goal_pose``, the goal's depths (else ``None``)."""
        if self.goal_pose is None:
            return self.s_star, None
        return camera_features(self.points, self.goal_pose, self.f)

    def lost(self) -> np.ndarray:
        """Per step, whether the image is lost ``(steps,)``."""
        out = np.zeros(self.steps, dtype=bool)
        for start, length in self.loss:
            out[start : start + length] = True
        return out


@dataclass(frozen=True)
class IbvsResult:
    """One run: per step ``k`` (time ``t[k] = k dt``) the true features ``s_true (steps, n, 2)``, those the controller
    used ``s_est``, ``errors[k] = ||s_true - s_est||`` (Euclidean over the ``2n`` entries; 0 while seen), the
    camera's ``twist (steps, 6)``, the poses ``pose (steps + 1, 4, 4)`` (``pose[k + 1]`` after step ``k``),
    ``lost (steps,)``, ``success`` (``max |s - s*| <= tolerance`` at the end) and ``steps``: the first step
    at which the true image is within the tolerance (``None`` if never)."""

    t: np.ndarray
    s_true: np.ndarray
    s_est: np.ndarray
    errors: np.ndarray
    twist: np.ndarray
    pose: np.ndarray
    lost: np.ndarray
    final_error: float
    success: bool
    steps: int | None


def ibvs_twist(s, z, s_star, gain: float, f: float = 1.0) -> np.ndarray:
    """``v = -gain pinv(L(s, z)) (s - s*)`` for ``s``, ``s*`` ``(n, 2)`` and ``z`` ``(n, 1)``."""
    return -gain * np.linalg.pinv(Points().interaction(s, z, f)) @ (s - s_star).ravel()


class _Body:
    """The platform's side of the loop: its input for a twist, its configuration and the camera's true pose."""

    def __init__(self, platform: str, task: IbvsTask):
        self.platform = create_platform(platform)
        self.task = task
        if self.platform.name == "free-camera":
            self.q, self.offset = None, None
        elif hasattr(self.platform, "camera_pose"):  # an arm: it starts at its ready pose, the camera at pose_0
            if task.motion != "exact":
                raise ValueError(f"motion = {task.motion!r} is for the free camera; an arm moves by its kinematics")
            self.q = np.asarray(self.platform.robot.qr, dtype=float)
            self.offset = task.pose_0 @ np.linalg.inv(self.platform.camera_pose(self.q))
        else:
            raise ValueError(f"platform must be 'free-camera' or an arm, got platform = {platform!r}")

    def input(self, v: np.ndarray) -> np.ndarray:
        return v if self.q is None else np.linalg.pinv(self.platform.jacobian(self.q)) @ v

    def move(self, pose: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(twist, pose after dt)``; the arm's configuration advances."""
        dt = self.task.dt
        if self.q is None:
            step = mvtb_delta(u * dt) if self.task.motion == "mvtb" else pose_step(u, dt)
            return u.copy(), pose @ step
        twist = self.platform.camera_twist(u, self.q)
        self.q = self.platform.advance(self.q, u, dt)
        return twist, self.offset @ self.platform.camera_pose(self.q)


def run_ibvs(task: IbvsTask, estimator="exact", platform: str = "free-camera") -> IbvsResult:
    """The closed loop of the module docstring; ``estimator`` a name of :func:`estimators.create` (or a
    :class:`estimators.platform_flows.PlatformEstimator`) for the platform with ``points``."""
    if not isinstance(task, IbvsTask):
        raise ValueError(f"task must be an IbvsTask, got task = {task!r}")
    body = _Body(platform, task)
    est = estimators.create(estimator, platform=body.platform, features="points") \
        if isinstance(estimator, str) else estimator
    s_star, z_star = task.goal()
    lost, n, f = task.lost(), task.points.shape[0], task.f
    pose = task.pose_0.copy()
    s_true, s_used = np.empty((task.steps, n, 2)), np.empty((task.steps, n, 2))
    twists, poses = np.empty((task.steps, 6)), [pose]
    psi = u = q_prev = None
    for k in range(task.steps):
        s, z = camera_features(task.points, pose, f)
        if not (z > 0).all():
            raise ValueError(f"a point went behind the camera at step {k}: depth z = {z.ravel()}")
        if lost[k]:
            psi = np.asarray(est.propagate(psi, u, q_prev, task.dt), dtype=float)
        else:
            psi = Points().join(s, z)
        s_k, z_k = Points().split(psi)
        q_prev = None if body.q is None else body.q.copy()
        v = ibvs_twist(s_k, z_star if task.depth == "desired" else z_k, s_star, task.gain, f)
        u = body.input(v)
        twists[k], pose = body.move(pose, u)
        s_true[k], s_used[k] = s, s_k
        poses.append(pose)
    return _result(task, s_true, s_used, twists, np.stack(poses), lost, s_star)


def _result(task, s_true, s_used, twists, poses, lost, s_star) -> IbvsResult:
    errors = np.linalg.norm((s_true - s_used).reshape(task.steps, -1), axis=1)
    s_end = camera_features(task.points, poses[-1], task.f)[0]
    final = float(np.abs(s_end - s_star).max())
    within = np.flatnonzero(np.abs(s_true - s_star).reshape(task.steps, -1).max(axis=1) <= task.tolerance)
    return IbvsResult(t=np.arange(task.steps) * task.dt, s_true=s_true, s_est=s_used, errors=errors, twist=twists,
                      pose=poses, lost=lost, final_error=final, success=final <= task.tolerance,
                      steps=int(within[0]) if within.size else None)


def compare_ibvs(task: IbvsTask, names=("exact", "rk4", "euler", "hold-last"),
                 platform: str = "free-camera") -> list[dict[str, object]]:
    """One row per estimator: ``max_error`` and ``rms_error`` of ``||s - s~||`` over the lost steps, ``final_error``
    (``max |s - s*|`` at the end), ``success`` and ``steps`` (:class:`IbvsResult`)."""
    rows = []
    for name in names:
        r = run_ibvs(task, name, platform)
        e = r.errors[r.lost]
        rows.append({"estimator": name, "max_error": float(e.max()) if e.size else 0.0,
                     "rms_error": float(np.sqrt(np.mean(e**2))) if e.size else 0.0,
                     "final_error": r.final_error, "success": r.success, "steps": r.steps})
    return rows
