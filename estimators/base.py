"""The one estimator interface every reconstruction method implements.

An estimator propagates the paper's state
``psi = [X1, Y1, ..., Xn, Yn, z1, ..., zn]`` over one control period
``[t_k, t_k + dt]`` with ``qdot = (v, omega, varpi)`` held and the pan angle
``theta_k`` known (eq. (5)). ``propagate`` is pure: it reads its arguments
and the estimator's frozen parameters, and changes nothing.

The closed loop needs a little more than ``propagate``: start from a
measurement, carry a covariance (filters), fold in new measurements of the
visible points. That is the *stateful layer*, still free of hidden state:
every method takes an :class:`EstimatorState` and returns a new one.

To implement a new estimator
----------------------------
1. Subclass :class:`Estimator` and set the class data: ``name``, ``order``
   (an int, or ``None`` with ``exact = True`` for a closed form),
   ``batched`` (does ``_propagate`` handle a leading batch axis natively),
   ``differentiable``, ``provides_covariance``, ``learns_depth`` (a filter
   that estimates the depths itself from the features) and ``baseline``
   (True only for comparison baselines that do not reconstruct the motion).
   An option that changes one of them (a solver's method changes its order)
   sets it on the instance in ``__init__``: ``properties()`` called on an
   instance reports it.
2. Implement ``_propagate(psi, qdot, theta, dt)``. It receives validated,
   2-D float arrays: ``psi`` ``(B, 3n)`` with every ``z > 0``, ``qdot``
   ``(B, 3)`` or ``(1, 3)``, ``theta`` and ``dt`` ``(B,)`` or ``(1,)``, all
   finite and ``dt > 0``. It returns ``(B, 3n)``. If ``batched`` is False
   it is called once per sample with ``B = 1``. The public ``propagate``
   checks inputs and results around it, whatever the subclass declares;
   never override ``propagate`` itself. (The built-ins' speed-ups, a fast
   path for one sample and checks made inside their own loops, are declared
   in the private ``_fast_path``, a :class:`FastPath`: not part of the
   interface, and a plugin needs none of it.)
3. Optionally accept options as keyword arguments in ``__init__`` (call
   ``super().__init__(geometry=..., f=...)`` first), and validate them with
   errors that name the option (``estimators._checks`` has the checks).
4. Filters override :meth:`Estimator.predict` and :meth:`Estimator.update`
   to carry ``EstimatorState.cov``; what an estimator carries between calls
   goes in ``EstimatorState.memory`` as a frozen dataclass of its own (as
   :class:`estimators.kalman.FilterMemory`).
5. Register it: ``estimators.register("my-name", MyEstimator)`` at run time
   (a plain function returning an estimator works too, with its properties
   given as ``properties={...}``: they are never read by building one), or in your
   package's ``pyproject.toml``::

       [project.entry-points."visloss.estimators"]
       my-name = "my_package.module:MyEstimator"

   ``estimators.spec("my-name")`` then gives its factory and properties to
   ``visloss run``, ``compare`` and the rest.
6. Run the shared suite on it: ``tests/estimators/test_estimator_contract.py`` is
   parametrized over :func:`estimators.names`, so a registered plugin is
   tested like the built-ins.

The controller (:class:`control.controller.SwitchingController`) owns the
lifecycle: ``reset`` at the first image, ``update`` while points are seen,
``predict`` with the encoders' velocities after each period.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

import numpy as np

from estimators._checks import (  # noqa: F401  (re-exported: the checks an implementation may call)
    DepthCrossingError, EstimatorResultError, check_covariance, check_inputs, check_result, in_domain,
    raise_if_depth_crossing, raise_if_implementation_fault, row, check_psi_values, scalar, screen_single_sample,
    single_sample_arrays,
)
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry


@dataclass(frozen=True)
class Measurement:
    """What the camera gives at one instant.

    s: measured features ``(2n,)``, in units of ``f``; entries of points not visible are ignored.
    visible: per-point visibility ``(n,)``; ``None`` means all visible.
    z: depths ``(n,)`` if some source knows them (the paper's assumption), else ``None``.
    R: feature-noise covariance ``(2n, 2n)``, in units of ``f`` squared, for filters.
    """

    s: np.ndarray
    visible: np.ndarray | None = None
    z: np.ndarray | None = None
    R: np.ndarray | None = None

    def visible_mask(self) -> np.ndarray:
        n = np.shape(self.s)[-1] // 2
        if self.visible is None:
            return np.ones(n, dtype=bool)
        mask = np.asarray(self.visible, dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"visible must have shape ({n},), got shape {mask.shape}")
        return mask


@dataclass(frozen=True)
class Capabilities:
    """What an estimator is, as typed data (read by attribute, never by a string key): its ``order`` (``None``:
    exact or adaptive), whether it is ``exact``, ``batched`` (a leading batch axis in one call),
    ``differentiable`` (through JAX), whether it ``provides_covariance`` (a filter), is a comparison
    ``baseline`` that does not reconstruct the motion, ``learns_depth`` (its updates estimate depths) and, for a
    filter, the registered ``flow`` that carries its mean (a filter is never ``exact`` itself: its mean is its
    flow's, its covariance a linearization or a sigma-point approximation)."""

    order: int | None = None
    exact: bool = False
    batched: bool = True
    differentiable: bool = False
    provides_covariance: bool = False
    baseline: bool = False
    learns_depth: bool = False
    flow: str | None = None

    @classmethod
    def of(cls, properties) -> "Capabilities":
        """The capabilities in a :meth:`Estimator.properties` mapping (its ``name`` aside)."""
        return cls(**{f: properties[f] for f in cls.__dataclass_fields__ if f in properties})


@dataclass(frozen=True)
class EstimatorState:
    """Estimate of ``psi`` (``(3n,)``), its covariance if the estimator has one, and any memory."""

    psi: np.ndarray
    cov: np.ndarray | None = None
    memory: Mapping[str, Any] = field(default_factory=dict)

    def replace(self, **changes) -> "EstimatorState":
        return dataclasses.replace(self, **changes)


def order_label(properties: Mapping[str, Any]) -> str:
    """``"exact"``, ``"baseline"``, a filter's flow (``"on exact"``), the order as text, or ``"adaptive"`` (no
    fixed order), from properties."""
    caps = Capabilities.of(properties)
    if caps.exact:
        return "exact"
    if caps.baseline:
        return "baseline"
    if caps.flow:
        return f"on {caps.flow}"
    return str(caps.order) if caps.order else "adaptive"


@dataclass(frozen=True)
class FastPath:
    """What an implementation checks itself, so that :meth:`Estimator.propagate` skips that pass (the
    built-ins' private ``_fast_path``; the default checks everything around ``_propagate``).

    result_checked: ``_propagate`` itself guarantees a finite result with ``z > 0`` (raising
        :class:`DepthCrossingError` otherwise).
    inputs_checked: ``_propagate`` tests every entry of ``psi`` (finite, ``z > 0``) as it reads it and
        calls :func:`estimators._checks.check_psi_values` on what fails.
    single_sample: how :meth:`Estimator._propagate_one` takes one sample: ``False`` (no fast path),
        ``True`` for a screened sample as Python floats, ``"raw"`` for the arguments as the caller gave
        them (the hook then screens types and values itself and answers ``None`` unless inputs and
        result are finite with ``z > 0``, ``dt > 0``).
    """

    result_checked: bool = False
    inputs_checked: bool = False
    single_sample: bool | str = False

    def __post_init__(self):
        if self.single_sample not in (False, True, "raw"):
            raise ValueError(f"single_sample must be False, True or 'raw', got single_sample = {self.single_sample!r}")


class _class_or_instance:
    """A method that receives the class when called on it and the instance when called on one."""

    def __init__(self, func):
        self.func = func
        self.__doc__ = func.__doc__

    def __get__(self, obj, cls):
        return functools.partial(self.func, cls if obj is None else obj)


class _capabilities_attribute:
    """``Estimator.capabilities``: the :class:`Capabilities` of :meth:`Estimator.properties`, read as an attribute of
    the class (what it declares) or of an instance (with the values its options set)."""

    def __get__(self, obj, cls) -> Capabilities:
        return Capabilities.of((cls if obj is None else obj).properties())


class Estimator:
    """Base class: checks inputs, normalizes shapes, and defines the stateful layer.

    Subclasses fill :meth:`_propagate` (see the module docstring for the recipe).
    """

    name: ClassVar[str] = ""
    order: ClassVar[int | None] = None
    exact: ClassVar[bool] = False
    batched: ClassVar[bool] = True
    differentiable: ClassVar[bool] = False
    provides_covariance: ClassVar[bool] = False
    #: True for comparison baselines that do not reconstruct the motion (e.g. ``hold-last``):
    #: the shared suite checks their interface, not their accuracy.
    baseline: ClassVar[bool] = False
    #: True for a filter that estimates the depths from the features itself (given none while the
    #: landmark is seen, it starts from a guess and learns them).
    learns_depth: ClassVar[bool] = False
    #: A filter's flow: the registered name of the estimator that carries its mean (``None``: not a filter).
    flow: ClassVar[str | None] = None
    #: How much of :meth:`propagate`'s checking the implementation does itself (private: built-ins only).
    _fast_path: ClassVar[FastPath] = FastPath()

    def __init__(
        self,
        geometry: RobotGeometry | None = None,
        *,
        Dx: float | None = None,
        Cx: float | None = None,
        Cy: float | None = None,
        f: float = 1.0,
    ):
        geometry = geometry if geometry is not None else PAPER_SIM_GEOMETRY
        changes = {k: v for k, v in (("Dx", Dx), ("Cx", Cx), ("Cy", Cy)) if v is not None}
        self.geometry = dataclasses.replace(geometry, **changes) if changes else geometry
        f = scalar("f", f)
        if not f > 0:
            raise ValueError(f"f must be > 0, got f = {f!r}")
        self.f = f

    def __repr__(self) -> str:
        g = self.geometry
        return f"{type(self).__name__}(Dx={g.Dx}, Cx={g.Cx}, Cy={g.Cy}, f={self.f})"

    @_class_or_instance
    def properties(self_or_cls) -> dict[str, Any]:
        """The declared properties, for tables and for choosing an estimator.

        Called on the class: what the class declares. Called on an instance: the same, with the
        values its options set (``scipy`` with ``method="RK45"`` has ``order`` 5, not DOP853's 8).
        """
        return {
            "name": self_or_cls.name,
            "order": self_or_cls.order,
            "exact": self_or_cls.exact,
            "batched": self_or_cls.batched,
            "differentiable": self_or_cls.differentiable,
            "provides_covariance": self_or_cls.provides_covariance,
            "baseline": self_or_cls.baseline,
            "learns_depth": self_or_cls.learns_depth,
            "flow": self_or_cls.flow,
        }

    capabilities = _capabilities_attribute()

    @_class_or_instance
    def order_label(self_or_cls) -> str:
        """:func:`order_label` of :meth:`properties`."""
        return order_label(self_or_cls.properties())

    # -- the pure propagation ------------------------------------------------
    def propagate(self, psi, qdot, theta, dt) -> np.ndarray:
        """``psi`` at ``t_k + dt`` from ``psi`` at ``t_k`` with ``qdot`` held, eq. (5).

        psi: ``(3n,)`` or ``(B, 3n)``; qdot: ``(3,)`` or ``(B, 3)``; theta: scalar or ``(B,)``;
        dt: scalar or ``(B,)``, seconds, > 0. Returns an array of the shape of ``psi``.
        Raises ``ValueError`` naming the parameter for bad input, and
        :class:`DepthCrossingError` if a depth reaches 0 within the period.
        """
        fast = self._fast_path
        if fast.single_sample == "raw":
            out = self._propagate_one(psi, qdot, theta, dt)
            if out is not None:
                return out
        elif fast.single_sample:
            args = screen_single_sample(psi, qdot, theta, dt)
            if args is not None:
                out = self._propagate_one(*args)
                if out is not None:
                    return np.array(out)
        # a single sample keeps the base test: its message names psi[i], not psi[0, i]
        whole = not (fast.inputs_checked and isinstance(psi, np.ndarray) and psi.ndim == 2)
        psi2, qdot2, theta2, dt2, single = check_inputs(psi, qdot, theta, dt, psi_values=whole)
        # A point that reaches the camera plane divides by ~0 inside a scheme;
        # check_result turns the non-finite or non-positive result into a clear error.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if self.batched or psi2.shape[0] == 1:
                out = self._propagate(psi2, qdot2, theta2, dt2)
            else:
                out = self._propagate_rows(psi2, qdot2, theta2, dt2)
        out = self._own_result(out, psi, psi2.shape)
        if not fast.result_checked and not in_domain(out):
            # a NaN from an implementation whose inputs cannot cross nor overflow is its own fault: say so
            raise_if_implementation_fault(out, psi2, qdot2, theta2, dt2, self.geometry, self.f,
                                          f"{type(self).__name__}._propagate{self._named()}")
            check_result(out, psi2, qdot2, theta2, dt2)
        return out[0] if single else out

    def _propagate_rows(self, psi, qdot, theta, dt) -> np.ndarray:
        """``_propagate`` one sample at a time (``batched = False``); a depth crossing names its sample of the batch."""
        rows = []
        for b in range(psi.shape[0]):
            try:
                rows.append(self._propagate(psi[b : b + 1], row(qdot, b), row(theta, b), row(dt, b)))
            except DepthCrossingError as exc:
                raise exc.in_batch(b) from exc
        return np.concatenate(rows)

    def _own_result(self, out, psi, shape) -> np.ndarray:
        """``_propagate``'s result as a float64 array of ``shape`` that shares no memory with the caller's ``psi``."""
        if type(out) is not np.ndarray or out.dtype != np.float64:
            out = np.asarray(out, dtype=float)
        if out.shape != shape:
            raise EstimatorResultError(f"{type(self).__name__}._propagate returned shape {out.shape} for psi of shape "
                                       f"{shape}{self._named()}")
        # an implementation may return its (validated) input, which can be the caller's own array
        return out.copy() if isinstance(psi, np.ndarray) and np.may_share_memory(out, psi) else out

    def _named(self) -> str:
        """`` (estimator 'name')`` after the class in a message, if the class declares a name."""
        return f" (estimator {self.name!r})" if self.name else ""

    def _propagate(self, psi: np.ndarray, qdot: np.ndarray, theta: np.ndarray, dt: np.ndarray) -> np.ndarray:
        raise NotImplementedError(f"{type(self).__name__} must implement _propagate")

    def _propagate_one(self, psi, qdot, theta: float, dt: float):
        """Optional fast path for one sample (see :class:`FastPath`).

        With ``single_sample = True``: ``psi`` and ``qdot`` are lists of finite Python floats
        (``z > 0``, ``dt > 0``); returns the propagated ``psi`` as a list. With ``"raw"``: the four
        arguments exactly as ``propagate`` got them, of any type and not checked at all; returns a new
        array that the caller may keep. Either returns ``None`` to take the checked array path, which
        reports what is wrong.
        """
        return None

    # -- the stateful layer used by the closed loop --------------------------
    def reset(self, measurement: Measurement, z=None) -> EstimatorState:
        """State from a full measurement and depths (``z`` overrides ``measurement.z``)."""
        z = measurement.z if z is None else z
        if z is None:
            raise ValueError("z is required to reset an estimator: the camera does not measure depth")
        s = np.asarray(measurement.s, dtype=float)
        psi = np.concatenate([s, np.asarray(z, dtype=float)])
        check_inputs(psi, np.zeros(3), 0.0, 1.0)
        return EstimatorState(psi=psi)

    def predict(self, state: EstimatorState, qdot, theta, dt) -> EstimatorState:
        """State at ``t_k + dt`` (the image is lost): propagation of the mean."""
        return state.replace(psi=self.propagate(state.psi, qdot, theta, dt))

    def update(self, state: EstimatorState, measurement: Measurement) -> EstimatorState:
        """Fold in a measurement: visible points take the measured features (and depths, if given).

        Without a noise model the measurement is trusted: this is what the
        paper does while the image is available. Filters override this.
        """
        mask = measurement.visible_mask()
        psi = np.array(state.psi, dtype=float)
        n = mask.size
        s_meas = np.asarray(measurement.s, dtype=float)
        feat = np.repeat(mask, 2)
        psi[: 2 * n][feat] = s_meas[feat]
        if measurement.z is not None:
            psi[2 * n :][mask] = np.asarray(measurement.z, dtype=float)[mask]
        return state.replace(psi=psi)
