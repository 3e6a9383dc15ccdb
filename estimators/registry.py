"""Names to estimator factories: built-ins, run-time registrations and entry-point plugins.

Built-ins are ``"module:attr"`` strings imported on first use (CasADi and
scipy load only when asked for). A built-in that needs an optional extra
(``exact-numba``: ``pip install "visloss[fast]"``) is listed only where its
module is installed; asking for it elsewhere says what to install. Third-party packages declare

    [project.entry-points."visloss.estimators"]
    my-name = "my_package.module:MyEstimator"

The group is read lazily, on the first lookup or listing that needs it,
never at import time; a plugin that fails to load warns with its name and
is skipped, so one broken package cannot break the others.

Each name has a :class:`EstimatorSpec` (as Gymnasium's ``EnvSpec``): its
factory and its declared properties. A class declares its own; a plain
function declares them at registration (``register(name, fn,
properties={...})``) or as its own ``properties`` attribute (a mapping, for
an entry point that names a function). :func:`spec` never builds an
estimator to read them, so every factory works wherever properties are
read (``visloss run``, ``compare``, ``estimators``) without running it.
"""

from __future__ import annotations

import importlib
import importlib.util
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from robot.plugins import load_factory, read_group

ENTRY_POINT_GROUP = "visloss.estimators"

_BUILTINS: dict[str, str] = {
    "exact": "estimators.exact:ExactEstimator",
    "euler": "estimators.runge_kutta:EulerEstimator",
    "rk4": "estimators.runge_kutta:RK4Estimator",
    "abm4": "estimators.runge_kutta:AdamsBashforthMoultonEstimator",
    "casadi": "estimators.casadi_cvodes:CasadiEstimator",
    "scipy": "estimators.scipy_ivp:ScipyEstimator",
    "hold-last": "estimators.hold_last:HoldLastEstimator",
    "ekf": "estimators.ekf:EKFEstimator",
    "ukf": "estimators.ukf:UKFEstimator",
    "ekf-rk4": "estimators.ekf:EKFRK4Estimator",
    "exact-jax": "estimators.exact_jax:ExactJaxEstimator",
}
#: What each built-in declares where it differs from :meth:`Estimator.properties`'s defaults, so that listing
#: the estimators (``visloss estimators``) imports none of their backends (filterpy, scipy.integrate and numba
#: take 0.5-1 s each). ``tests/estimators/test_registry.py`` checks every entry against its class.
_BUILTIN_PROPERTIES: dict[str, dict[str, Any]] = {
    "exact": {"exact": True},
    "euler": {"order": 1},
    "rk4": {"order": 4},
    "abm4": {"order": 4},
    "casadi": {},
    "scipy": {"order": 8, "batched": False},
    "hold-last": {"baseline": True},
    "ekf": {"provides_covariance": True, "learns_depth": True, "flow": "exact"},
    "ukf": {"provides_covariance": True, "learns_depth": True, "flow": "exact"},
    "ekf-rk4": {"provides_covariance": True, "learns_depth": True, "flow": "rk4"},
    "exact-jax": {"exact": True, "differentiable": True},
    "exact-numba": {"exact": True},
}
#: Built-ins that need an optional extra: name -> (factory, the module it needs, the extra that installs it).
#: Registered only where that module is installed (looked up, not imported, on first use).
_OPTIONAL: dict[str, tuple[str, str, str]] = {
    "exact-numba": ("estimators.exact_numba:ExactNumbaEstimator", "numba", "fast"),
}

_registry: dict[str, str | Callable[..., Any]] = dict(_BUILTINS)
_declared: dict[str, Mapping[str, Any]] = {}  # properties declared at registration, by name
_plugin_names: set[str] = set()  # names that came from entry points, loaded or not
_plugins_loaded = False


class PluginWarning(UserWarning):
    """A ``visloss.estimators`` entry point could not be read or loaded."""


@dataclass(frozen=True)
class EstimatorSpec:
    """A registered name: its factory and the properties it declares (``Estimator.properties()``'s keys)."""

    name: str
    factory: Callable[..., Any]
    properties: Mapping[str, Any] = field(default_factory=dict)

    @property
    def capabilities(self):
        """:class:`estimators.base.Capabilities` of the properties, typed."""
        from estimators.base import Capabilities

        return Capabilities.of(self.properties)

    def create(self, **options):
        """The estimator, built with ``options``."""
        return self.factory(**options)

    def __getitem__(self, key: str) -> Any:
        return self.properties[key]


def register(name: str, factory: str | Callable[..., Any], *, overwrite: bool = False,
             properties: Mapping[str, Any] | None = None) -> None:
    """Register ``factory`` (a callable returning an estimator, or a ``"module:attr"`` string) as ``name``.

    ``properties`` declares what the factory builds, with the keys of :meth:`estimators.Estimator.properties`
    (the others take the base class's defaults); without it they are read from the class, or from a
    function's own ``properties`` mapping. A plain function with neither cannot be described: :func:`spec`
    raises ``TypeError`` for it rather than call it.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got name = {name!r}")
    if not (callable(factory) or (isinstance(factory, str) and ":" in factory)):
        raise ValueError(f"factory must be callable or a 'module:attr' string, got factory = {factory!r}")
    if name in _registry and not overwrite:
        raise ValueError(f"estimator {name!r} is already registered; pass overwrite=True to replace it")
    if properties is not None and not isinstance(properties, Mapping):
        raise ValueError(f"properties must be a mapping, got properties = {properties!r}")
    _registry[name] = factory
    _declared.pop(name, None)
    if properties is not None:
        _declared[name] = dict(properties)


def unregister(name: str) -> None:
    """Remove a registration (built-ins included); unknown names raise ``KeyError``."""
    if name not in _registry:
        raise KeyError(f"no estimator named {name!r}")
    del _registry[name]
    _declared.pop(name, None)


def _load_plugins() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for name, (target, module, _) in _OPTIONAL.items():
        if name not in _registry and importlib.util.find_spec(module) is not None:
            _registry[name] = target
    for ep in read_group(ENTRY_POINT_GROUP, PluginWarning):
        if ep.name not in _registry:
            _registry[ep.name] = ep
            _plugin_names.add(ep.name)


def reload_plugins() -> None:
    """Read the entry-point group again (after installing a plugin in a running session)."""
    global _plugins_loaded
    for key in _plugin_names:
        _registry.pop(key, None)
        _declared.pop(key, None)
    _plugin_names.clear()
    _plugins_loaded = False
    _load_plugins()


def _resolve(name: str, target) -> Callable[..., Any] | None:
    try:
        return load_factory(target)
    except Exception as exc:
        if name in _BUILTINS or name in _OPTIONAL:
            raise
        warnings.warn(f"estimator plugin {name!r} failed to load and is skipped: {exc!r}", PluginWarning, stacklevel=4)
        _registry.pop(name, None)
        return None


def names() -> list[str]:
    """Every registered estimator name: built-ins, run-time registrations and plugins."""
    _load_plugins()
    return sorted(_registry)


def get(name: str) -> Callable[..., Any]:
    """The factory registered as ``name``; an unknown name lists the valid ones."""
    if name not in _registry:
        _load_plugins()
    if name in _registry:
        factory = _resolve(name, _registry[name])
        if factory is not None:
            _registry[name] = factory
            return factory
    if name in _OPTIONAL:
        _, module, extra = _OPTIONAL[name]
        raise ValueError(f"estimator {name!r} needs {module}, which is not installed: pip install \"visloss[{extra}]\"")
    raise ValueError(f"unknown estimator {name!r}; valid names: {', '.join(names())}")


def spec(name: str) -> EstimatorSpec:
    """The :class:`EstimatorSpec` of ``name``: its factory and declared properties."""
    factory = get(name)
    props = _declared.get(name)
    if props is not None and "name" not in props:  # declared at registration: the rest takes the defaults
        from estimators.base import Estimator

        props = {**Estimator.properties(), "name": name, **props}
        _declared[name] = props
    if props is None:
        props = _factory_properties(name, factory)
        _declared[name] = props
    return EstimatorSpec(name, factory, dict(props))


def _factory_properties(name: str, factory) -> dict[str, Any]:
    """What ``factory`` declares without being called: a class's ``properties()``, or a function's ``properties``
    mapping over the base class's defaults; else a ``TypeError`` saying how to declare them."""
    if isinstance(factory, type) and hasattr(factory, "properties"):
        return factory.properties()
    declared = getattr(factory, "properties", None)
    if isinstance(declared, Mapping):
        from estimators.base import Estimator

        return {**Estimator.properties(), "name": name, **declared}
    raise TypeError(f"estimator {name!r}: its factory {factory!r} declares no properties, and spec() does not build an "
                    f"estimator to read them; register it with properties={{...}} (the keys of Estimator.properties()), "
                    "give the function a properties mapping, or register an estimators.Estimator subclass")


def declared_properties(name: str) -> dict[str, Any]:
    """The properties ``name`` declares, as :func:`spec` gives them, without importing a built-in's module
    (plugins and run-time registrations are read as :func:`spec` reads them)."""
    if name not in _registry:
        _load_plugins()
    if name in _BUILTIN_PROPERTIES and _registry.get(name) == _BUILTINS.get(name, _OPTIONAL.get(name, ("",))[0]):
        from estimators.base import Estimator

        return {**Estimator.properties(), "name": name, **_BUILTIN_PROPERTIES[name]}
    return dict(spec(name).properties)


def capabilities(name: str):
    """:class:`estimators.base.Capabilities` of ``name``, as :func:`declared_properties` reads them (no built-in's
    module imported)."""
    from estimators.base import Capabilities

    return Capabilities.of(declared_properties(name))


#: The names :func:`create` builds for a platform or features other than the paper's, and what each is there.
PLATFORM_NAMES: dict[str, str] = {"euler": "euler", "rk4": "rk4", "scipy": "scipy", "exact": "exact",
                                  "hold-last": "hold-last"}


def _is_default_pair(platform, features) -> bool:
    return platform in (None, "cart-pan") and features in (None, "points")


def _create_for_platform(name, platform, features, options):
    """``name`` as :class:`estimators.platform_flows.PlatformEstimator` for the pair (``hold-last``: its state
    kept as it is), or a ``ValueError`` naming ``platform`` and the names that take one."""
    from estimators.platform_flows import PlatformEstimator

    pair = {"platform": "cart-pan" if platform is None else platform,
            "features": "points" if features is None else features}
    if name not in PLATFORM_NAMES:
        raise ValueError(f"estimator {name!r} is for the paper's pair (platform 'cart-pan' with features 'points'), got "
                         f"platform = {pair['platform']!r} with features = {pair['features']!r}; the names that take "
                         f"another platform or features: {', '.join(PLATFORM_NAMES)}")
    if name == "hold-last":
        return _platform_hold_last()(**pair, method="euler", **options)
    return PlatformEstimator(**pair, method=PLATFORM_NAMES[name], **options)


def _platform_hold_last():
    import numpy as np

    from estimators.platform_flows import PlatformEstimator

    class PlatformHoldLast(PlatformEstimator):
        """The baseline on any platform: the features and depths kept as they were when the image was lost."""

        def properties(self):
            return {**super().properties(), "name": "hold-last", "order": None, "baseline": True}

        def propagate(self, psi, u, q, dt):
            psi = np.array(psi, dtype=float)
            self.features.check_depth(self.features.split(psi if psi.ndim == 2 else psi[None])[1])
            return psi

    return PlatformHoldLast


def create(name_or_estimator, *, platform=None, features=None, **options):
    """An estimator by registered name or class (with keyword options such as ``Dx``, ``f``), or an instance as is.

    ``platform`` (a name of :mod:`robot.platforms`, or a platform) and ``features`` (``"points"``, ``"lines"``):
    for another pair than the paper's (``cart-pan`` with ``points``, which builds the registered estimators
    as without them), ``euler``, ``rk4``, ``scipy``, ``exact`` and ``hold-last`` build
    :class:`estimators.platform_flows.PlatformEstimator` for it (options ``substeps``, ``f``)."""
    if not _is_default_pair(platform, features):
        if not isinstance(name_or_estimator, str):
            raise ValueError(f"platform and features are given with a registered name, got {name_or_estimator!r}")
        return _create_for_platform(name_or_estimator, platform, features, options)
    if isinstance(name_or_estimator, type):
        if not hasattr(name_or_estimator, "propagate"):
            raise TypeError(f"create takes an estimator class, got the class {name_or_estimator.__name__}")
        return name_or_estimator(**options)
    if not isinstance(name_or_estimator, str):
        if not hasattr(name_or_estimator, "propagate"):
            raise TypeError(f"create takes a registered name, an estimator class or an instance, got {name_or_estimator!r}")
        if options:
            raise ValueError("options cannot be given with an estimator instance")
        return name_or_estimator
    return get(name_or_estimator)(**options)
