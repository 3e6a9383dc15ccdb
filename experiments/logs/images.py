"""Camera frames in a log, and the features a fiducial detector finds in them (``[features] source = "image"``).

Export: each period's frame rendered from the run's true pose and pan angle (:mod:`robot.sim.render`),
PNG-encoded in a ``sensor_msgs/msg/CompressedImage``; a period in which the run saw no point (a
failure, the hand, the marker out of sight) is an all-black frame, the image the run lost.

Replay: a ``sensor_msgs/msg/CompressedImage`` (any format OpenCV decodes) or a raw ``sensor_msgs/msg/Image``
(``mono8``, ``bgr8``, ``rgb8``, ``bgra8``, ``rgba8``) is decoded to grey, the ``[marker]`` is looked for
(:func:`robot.fiducial.detect_corners`) and its 4 corners become a features frame in the ``camera_px``
layout: ``(v - cy, cx - u)`` per corner, pixels from the principal point along the camera's X (down) and
Y (left), with the corners' depths from the marker's size. A frame where the marker is not found is a
frame with no point seen. The intrinsics are ``[geometry]``'s ``focal_px``, ``fy``, ``cx``, ``cy`` where
given, else CameraInfo's ``K``; ``cx``, ``cy`` in ROS's convention (pixel ``j`` centred on ``j``).
"""

from __future__ import annotations

import numpy as np

from experiments.logs import messages
from experiments.logs.config import LogError
from robot.fiducial import Marker, corner_depths, detect_corners, grey, opencv

#: the message types an image topic may carry
IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
PNG_FORMAT = "bgr8; png compressed bgr8"
_CHANNELS = {"mono8": (1, "rgb"), "rgb8": (3, "rgb"), "bgr8": (3, "bgr"), "rgba8": (4, "rgb"), "bgra8": (4, "bgr")}


def png_frame(ts, stamp_ns: int, rgb: np.ndarray):
    """An ``(H, W, 3)`` RGB uint8 frame as a PNG ``CompressedImage``."""
    cv2 = opencv()
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise LogError("OpenCV could not encode a frame as PNG")
    return messages.compressed_image(ts, stamp_ns, buf.tobytes(), PNG_FORMAT)


def frames(sc, log):
    """Per step ``k``, the frame ``rgb (H, W, 3)`` the run's camera saw (see the module docstring)."""
    from robot.sim.render import layout_of, render

    cam = sc.robot.camera.camera
    layout = layout_of(sc.scene.landmark)
    seen = np.asarray(log["visible"], dtype=bool).any(axis=1)
    for k in range(log["t"].size):
        if not seen[k]:
            yield np.zeros((cam.height, cam.width, 3), dtype=np.uint8)
        else:
            yield render(sc.scene.world, sc.scene.landmark, log["pose"][k], float(log["theta"][k]), sc.robot.geometry,
                         cam, layout=layout)


def decode(msg, topic: str) -> np.ndarray:
    """The grey ``(H, W)`` uint8 image of an ``Image`` or ``CompressedImage`` message."""
    if hasattr(msg, "format"):  # CompressedImage
        cv2 = opencv()
        img = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint8:
            raise LogError(f"{topic}: OpenCV cannot decode a CompressedImage of format {msg.format!r} to 8 bits")
        # decoded in colour, then made grey as the closed loop does (the decoder's own grey rounds otherwise)
        return img if img.ndim == 2 else grey(np.ascontiguousarray(img[..., :3]), "bgr")
    if msg.encoding not in _CHANNELS:
        raise LogError(f"{topic}: Image encoding {msg.encoding!r} is not read; a replay reads {', '.join(_CHANNELS)}")
    ch, order = _CHANNELS[msg.encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * ch or data.size < h * step:
        raise LogError(f"{topic}: an Image of {h} x {w} {msg.encoding} with step {step} holds {data.size} bytes")
    img = data[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    return img[..., 0] if ch == 1 else grey(np.ascontiguousarray(img[..., :3]), order)


def marker_of(cfg: dict) -> Marker:
    m = cfg["marker"]
    return Marker(m.get("dictionary", "DICT_4X4_50"), m.get("id", 0), float(m["size_m"]))


def _intrinsics(cfg: dict, camera: dict | None) -> tuple[float, float, float, float]:
    geo, cam = cfg["geometry"], camera or {}
    missing = [k for k, c in (("focal_px", "fx"), ("cx", "cx"), ("cy", "cy")) if k not in geo and c not in cam]
    if missing:
        raise LogError(f"features.source = 'image' needs the camera's intrinsics: no camera_info message and no "
                       f"geometry.{', geometry.'.join(missing)}")
    fx = float(geo.get("focal_px", cam.get("fx")))
    return fx, float(geo.get("fy", cam.get("fy", fx))), float(geo.get("cx", cam.get("cx"))), float(geo.get("cy", cam.get("cy")))


def features(found: list[tuple], cfg: dict, camera: dict | None) -> list[tuple]:
    """Features frames ``(ns, s_px, visible, depth)`` (``None``s where no point is seen) from ``(ns, corners)``."""
    marker = marker_of(cfg)
    if not any(c is not None for _, c in found):
        raise LogError(f"topic {cfg['topics']['image']!r}: marker {marker.id} of {marker.dictionary} is found in none of "
                       f"its {len(found)} frames (set [marker] dictionary and id)")
    fx, fy, cx, cy = _intrinsics(cfg, camera)
    out = []
    for ns, corners in found:
        if corners is None:
            out.append((ns, None, None, None))
            continue
        s = np.empty(8)
        s[0::2], s[1::2] = corners[:, 1] - cy, cx - corners[:, 0]
        out.append((ns, s, np.ones(4, dtype=bool), corner_depths(corners, marker.size, fx, fy, cx, cy)))
    return out


def detect(msg, topic: str, marker: Marker) -> np.ndarray | None:
    """The marker's corners ``(4, 2)`` (OpenCV pixels) in an image message, or ``None``."""
    return detect_corners(decode(msg, topic), marker)
