"""Platforms that carry the camera: the camera's twist from the platform's inputs and configuration.

>>> from robot import platforms
>>> cart = platforms.create("cart-pan")
>>> twist = cart.camera_twist(u=(0.2, 0.1, -0.3), q=(0.5,))  # (v, omega) of the camera, in its frame

Built-ins: ``cart-pan`` (the paper's robot, the default), ``cart-fixed``, ``free-camera`` and the arm
``panda`` (needs ``pip install "visloss[arm]"``). See :mod:`robot.platforms.base` to add one.
"""

from robot.platforms.arm import Arm
from robot.platforms.base import InputLimits, Platform
from robot.platforms.cart import CartFixed, CartPan, planar_twist
from robot.platforms.free_camera import FreeCamera
from robot.platforms.registry import (
    DEFAULT, ENTRY_POINT_GROUP, PlatformPluginWarning, create, describe, get, names, register, unregister,
)

__all__ = [
    "Arm",
    "DEFAULT",
    "ENTRY_POINT_GROUP",
    "CartFixed",
    "CartPan",
    "FreeCamera",
    "InputLimits",
    "Platform",
    "PlatformPluginWarning",
    "create",
    "describe",
    "get",
    "names",
    "planar_twist",
    "register",
    "unregister",
]
