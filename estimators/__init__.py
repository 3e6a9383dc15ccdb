"""Reconstruction of visual features and depths under total image loss: one interface, many methods.

>>> import estimators
>>> est = estimators.create("exact", Dx=0.1, Cx=0.05, Cy=0.02, f=1.0)
>>> psi1 = est.propagate(psi0, qdot, theta, dt)  # doctest: +SKIP

See :mod:`estimators.base` for the interface and how to add an estimator.
"""

from estimators.base import Capabilities, DepthCrossingError, Estimator, EstimatorResultError, EstimatorState, Measurement
from estimators.registry import (
    ENTRY_POINT_GROUP, EstimatorSpec, PluginWarning, capabilities, create, declared_properties, get, names, register, reload_plugins,
    spec, unregister,
)

__all__ = [
    "Capabilities",
    "ENTRY_POINT_GROUP",
    "DepthCrossingError",
    "Estimator",
    "EstimatorResultError",
    "EstimatorSpec",
    "EstimatorState",
    "Measurement",
    "PluginWarning",
    "capabilities",
    "create",
    "declared_properties",
    "get",
    "names",
    "register",
    "reload_plugins",
    "spec",
    "unregister",
]
