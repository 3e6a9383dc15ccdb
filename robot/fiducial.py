"""A square fiducial marker (OpenCV's ArUco) as a landmark of 4 points, and its detector.

A :class:`Marker` is a dictionary's name, a marker id and the side ``size`` (m) of its black
square: the ``n = 4`` landmark points are that square's outer corners, in ArUco's order (top-left,
top-right, bottom-right, bottom-left as seen facing the marker). The marker is ``k x k`` data cells
inside a one-cell black border (``k + 2`` cells a side); the white around it (the quiet zone) is the
landmark's target.

:func:`detect_corners` finds the marker in a grey image (``cv2.aruco.ArucoDetector``, corners refined
to sub-pixel by ``CORNER_REFINE_SUBPIX``) and :func:`corner_depths` gives each corner's depth from the
marker's size: the pose of the square from its 4 corners (``cv2.solvePnP``, ``SOLVEPNP_IPPE_SQUARE``),
each corner's ``z`` in the camera frame. Pixels here are OpenCV's and ROS's: the centre of pixel
``(row i, column j)`` is ``(u, v) = (j, i)``, so ``K``'s ``cx``, ``cy`` are in that convention.

OpenCV is optional (``pip install "visloss[images]"``): it is imported by the functions that need it,
and its absence is one :class:`OpenCVMissing` error naming that command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.checks import number, reject_boolean_fields

#: OpenCV's predefined dictionaries: name -> (data cells a side, number of markers).
DICTIONARIES = {
    **{f"DICT_{k}X{k}_{m}": (k, m) for k in (4, 5, 6, 7) for m in (50, 100, 250, 1000)},
    "DICT_ARUCO_ORIGINAL": (5, 1024), "DICT_APRILTAG_16h5": (4, 30), "DICT_APRILTAG_25h9": (5, 35),
    "DICT_APRILTAG_36h10": (6, 2320), "DICT_APRILTAG_36h11": (6, 587), "DICT_ARUCO_MIP_36h12": (6, 250),
}
#: ArUco's corner order, as seen facing the marker.
CORNERS = ("top-left", "top-right", "bottom-right", "bottom-left")


class OpenCVMissing(ImportError, ValueError):
    """OpenCV is not installed: the images' path needs it (the command line prints this in one line)."""


def opencv():
    """The ``cv2`` module, or :class:`OpenCVMissing` naming the install command."""
    try:
        import cv2
    except ImportError:
        raise OpenCVMissing('features from images need OpenCV: pip install "visloss[images]" '
                            "(opencv-python-headless)") from None
    if not hasattr(cv2, "aruco") or not hasattr(cv2.aruco, "ArucoDetector"):
        raise OpenCVMissing(f"OpenCV {cv2.__version__} has no cv2.aruco.ArucoDetector (4.8 or later has it): "
                            'pip install -U "visloss[images]"')
    return cv2


@dataclass(frozen=True)
class Marker:
    """An ArUco marker: ``dictionary`` (a name of :data:`DICTIONARIES`), ``id`` in it, ``size`` (m) of its black square."""

    dictionary: str = "DICT_4X4_50"
    id: int = 0
    size: float = 0.3

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        if self.dictionary not in DICTIONARIES:
            raise ValueError(f"dictionary must be one of OpenCV's {', '.join(DICTIONARIES)}, "
                             f"got dictionary = {self.dictionary!r}")
        count = DICTIONARIES[self.dictionary][1]
        if not (isinstance(self.id, int) and 0 <= self.id < count):
            raise ValueError(f"id must be an integer in [0, {count}) ({self.dictionary} has {count} markers), "
                             f"got id = {number(self.id)}")
        if not (isinstance(self.size, (int, float)) and math.isfinite(self.size) and self.size > 0):
            raise ValueError(f"size must be a finite side > 0 metres, got size = {number(self.size)}")

    @property
    def cells(self) -> int:
        """Cells a side, the black border included (``k + 2``)."""
        return DICTIONARIES[self.dictionary][0] + 2


_CELLS: dict[tuple[str, int], np.ndarray] = {}


def marker_cells(marker: Marker) -> np.ndarray:
    """``(k + 2, k + 2)`` bool, True where the cell is black: row 0 the top, column 0 the left, facing the marker."""
    key = (marker.dictionary, marker.id)
    if key not in _CELLS:
        cv2 = opencv()
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
        img = cv2.aruco.generateImageMarker(d, marker.id, marker.cells, borderBits=1)
        _CELLS[key] = np.asarray(img) < 128
    return _CELLS[key]


_DETECTORS: dict[str, object] = {}


def _detector(dictionary: str):
    if dictionary not in _DETECTORS:
        cv2 = opencv()
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        # a window of half a cell: the corner's two edges and none of the data cells (0.3 px -> 0.27 px at worst)
        if hasattr(params, "relativeCornerRefinmentWinSize"):  # OpenCV's spelling
            params.relativeCornerRefinmentWinSize = 0.5
        params.cornerRefinementWinSize = 10
        params.cornerRefinementMinAccuracy = 0.001
        params.cornerRefinementMaxIterations = 50
        _DETECTORS[dictionary] = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)
    return _DETECTORS[dictionary]


def grey(image: np.ndarray, order: str = "rgb") -> np.ndarray:
    """An ``(H, W, 3)`` uint8 image (channels ``order``: ``"rgb"`` or ``"bgr"``) as ``(H, W)`` grey (BT.601 luma)."""
    image = np.asarray(image)
    if image.ndim == 2:
        return image
    cv2 = opencv()
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY if order == "rgb" else cv2.COLOR_BGR2GRAY)


def detect_corners(grey: np.ndarray, marker: Marker) -> np.ndarray | None:
    """The marker's 4 corners ``(u, v)`` ``(4, 2)`` in :data:`CORNERS` order (OpenCV pixels, sub-pixel), or
    ``None`` where the marker with ``marker.id`` is not found in the ``(H, W)`` uint8 image."""
    grey = np.asarray(grey)
    if grey.ndim != 2 or grey.dtype != np.uint8:
        raise ValueError(f"grey must be an (H, W) uint8 image, got shape {grey.shape} and dtype {grey.dtype}")
    corners, ids, _ = _detector(marker.dictionary).detectMarkers(grey)
    if ids is None:
        return None
    hits = [c for c, i in zip(corners, np.ravel(ids)) if int(i) == marker.id]
    if len(hits) != 1:  # none, or the same id twice: which one is the landmark is unknown
        return None
    return np.asarray(hits[0], dtype=float).reshape(4, 2)


def corner_depths(corners: np.ndarray, size: float, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Depth ``z`` (m, along the optical axis) of each of the 4 corners, from the square's pose (IPPE_SQUARE)."""
    cv2 = opencv()
    h = 0.5 * size
    square = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])  # TL, TR, BR, BL (IPPE_SQUARE's)
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    ok, rvec, tvec = cv2.solvePnP(square, np.asarray(corners, dtype=float).reshape(4, 1, 2), K, None,
                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return np.full(4, np.nan)
    R, _ = cv2.Rodrigues(rvec)
    return (square @ R.T + tvec.reshape(1, 3))[:, 2]
