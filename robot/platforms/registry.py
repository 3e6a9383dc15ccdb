"""Platforms by name: built-ins, run-time registrations and entry-point plugins (as :mod:`estimators.registry`).

Built-ins are ``"module:attr"`` strings imported on first use (the arm loads the Robotics Toolbox only
when built). Third-party packages declare

    [project.entry-points."visloss.platforms"]
    my-robot = "my_package.module:MyPlatform"

The group is read lazily, on a lookup that misses or a listing, never at import time; a plugin that
fails to load warns with its name and is skipped.
"""

from __future__ import annotations

import warnings
from typing import Any, Callable

from robot.plugins import load_factory, read_group

ENTRY_POINT_GROUP = "visloss.platforms"
DEFAULT = "cart-pan"

_BUILTINS: dict[str, str] = {
    "cart-pan": "robot.platforms.cart:CartPan",
    "cart-fixed": "robot.platforms.cart:CartFixed",
    "free-camera": "robot.platforms.free_camera:FreeCamera",
    "panda": "robot.platforms.arm:Arm",
}
_registry: dict[str, Any] = dict(_BUILTINS)
_plugins_loaded = False


class PlatformPluginWarning(UserWarning):
    """A ``visloss.platforms`` entry point could not be read or loaded."""


def register(name: str, factory: str | Callable[..., Any], *, overwrite: bool = False) -> None:
    """Register ``factory`` (a callable returning a platform, or a ``"module:attr"`` string) as ``name``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got name = {name!r}")
    if not (callable(factory) or (isinstance(factory, str) and ":" in factory)):
        raise ValueError(f"factory must be callable or a 'module:attr' string, got factory = {factory!r}")
    if name in _registry and not overwrite:
        raise ValueError(f"platform {name!r} is already registered; pass overwrite=True to replace it")
    _registry[name] = factory


def unregister(name: str) -> None:
    """Remove a registration (built-ins included); unknown names raise ``KeyError``."""
    if name not in _registry:
        raise KeyError(f"no platform named {name!r}")
    del _registry[name]


def _load_plugins() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for ep in read_group(ENTRY_POINT_GROUP, PlatformPluginWarning):
        _registry.setdefault(ep.name, ep)


def _resolve(name: str, target) -> Callable[..., Any] | None:
    try:
        return load_factory(target)
    except Exception as exc:
        if name in _BUILTINS:
            raise
        warnings.warn(f"platform plugin {name!r} failed to load and is skipped: {exc!r}", PlatformPluginWarning,
                      stacklevel=4)
        _registry.pop(name, None)
        return None


def names() -> list[str]:
    """Every registered platform name: built-ins, run-time registrations and plugins."""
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
    raise ValueError(f"unknown platform {name!r}; valid names: {', '.join(names())}")


def describe(name: str) -> dict[str, object]:
    """``name``, ``inputs`` and ``configuration`` of a registered platform, read from its class without building
    it (``visloss platforms`` lists the arm where the Robotics Toolbox is not installed); a plain function
    registered as a factory is described by building it with no options."""
    factory = get(name)
    source = factory if isinstance(factory, type) else factory()
    return {"name": name, "inputs": list(source.inputs), "configuration": list(source.configuration)}


def create(name_or_platform=DEFAULT, **options):
    """A platform by registered name (with keyword options such as ``geometry``), or a platform instance as is."""
    if isinstance(name_or_platform, str):
        return get(name_or_platform)(**options)
    if not hasattr(name_or_platform, "camera_twist"):
        raise TypeError(f"create takes a registered platform name or a platform, got {name_or_platform!r}")
    if options:
        raise ValueError("options cannot be given with a platform instance")
    return name_or_platform
