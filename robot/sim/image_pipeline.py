"""Image processing of Fig. 5: colour segmentation, connected components, features and occluder borders.

:func:`extract` turns a camera image (:func:`robot.sim.render.render`, or any RGB
image in the same colours) into what the controller needs: the landmark's
features ``s`` (units of ``f``), which points are seen whole, and ``d_occ``.

1. *Colour segmentation.* Every pixel is given the class of the nearest of
   the known colours (background, target, occluder, point, and blends of the
   point colour over the target, which anti-aliased disc edges produce),
   through a lookup table on 5 bits per channel. The whole image is
   classified on every ``row_step``-th row only (occluders are vertical
   prisms and the target is tens of pixels tall, so this finds both, with the
   columns at full resolution); the landmark's bounding box is then
   classified at full resolution.
2. *Connected components* (:func:`scipy.ndimage.label`, 8-connected) of the
   point colour in that box are the discs. Occluders are vertical prisms,
   whose silhouettes are intervals of columns: an occluder region is a run of
   columns holding occluder pixels (the 2-D components projected on the
   columns, merged where they overlap in columns, which leaves every border
   that ``d_occ`` can use; a labelling of the whole image would cost more
   than the rest of the pipeline).
3. *Features.* A disc's centroid is weighted by its coverage ``alpha``, read
   back from the colour (``alpha = (c - T).(P - T) / |P - T|^2`` between the
   target colour ``T`` and the point colour ``P``), over the component grown
   by one pixel so the faint outer ring counts: sub-pixel, and unbiased for a
   whole disc. A disc is *whole* unless its support touches the image border,
   touches an occluder or background pixel, or is not disc-shaped (its area
   against its second moment, ``A / (2 pi M2)``, 1 for a disc, about 0.78 for
   a half disc, below ``min_roundness``); only whole discs are visible.
4. *Association* with the landmark's points: to the expected positions
   (e.g. the last known features or a prediction), nearest first under a
   gating distance (optimal assignment); without them, by the grid's known
   rows and columns when every point is seen (seen from the front, upright).
5. *Occluder borders* are the left and right columns of each occluder
   component. ``d_occ`` (as in :mod:`robot.sim.vision`) is the column gap
   between the visible features and the nearest border, 0 if they overlap,
   ``inf`` if there is none, 0 if no feature is visible. Only the occluder
   pixels in the rows of the visible discs count: an obstacle lower than the
   landmark's points in the image (the short wall of paper-sim) cannot hide
   them by moving sideways. The image has no depth, so an obstacle behind
   the landmark but beside it in the image counts too, which the geometric
   sensor (occluders nearer than the landmark only) would not count.

A landmark that is a fiducial marker (:mod:`robot.fiducial`) is measured by :func:`extract_marker`
instead: OpenCV's ArUco detector gives its 4 corners (all seen, or none), their depths from the
marker's size, and ``d_occ`` as in step 5 over the rows of the corners.

:func:`observe_image` is the image-based twin of
:meth:`robot.sim.vision.CameraSensor.observe`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from robot.camera import PinholeCamera
from robot.fiducial import Marker, corner_depths, detect_corners, grey
from robot.geometry import RobotGeometry
from robot.landmark import Landmark
from robot.sim.render import LandmarkLayout, RenderStyle, layout_of, render
from robot.sim.vision import CameraSensor, Observation
from robot.sim.world import World

#: Pixel classes of the segmentation.
C_BACKGROUND, C_TARGET, C_OCCLUDER, C_POINT, C_UNKNOWN = 0, 1, 2, 3, 4

_EIGHT = np.ones((3, 3), dtype=bool)
#: By class: may a disc's pixels lie there (target, point), must a whole disc not touch it (the rest)?
_LANDMARK_CLASS = np.array([False, True, False, True, False])
_BAD_CLASS = ~_LANDMARK_CLASS


def _dilate(a: np.ndarray) -> np.ndarray:
    """Grey dilation by the 3 x 3 square (max over the 8 neighbours), by shifted maxima."""
    g = a.copy()
    np.maximum(g[1:], a[:-1], out=g[1:])
    np.maximum(g[:-1], a[1:], out=g[:-1])
    h = g.copy()
    np.maximum(h[:, 1:], g[:, :-1], out=h[:, 1:])
    np.maximum(h[:, :-1], g[:, 1:], out=h[:, :-1])
    return h


@dataclass(frozen=True)
class ImageMeasurement:
    """What the image processing gives.

    s: ``(2n,)`` features in units of ``f``; ``nan`` where the point is not visible.
    visible: ``(n,)`` the point's disc is found whole.
    d_occ: pixels, as in :class:`robot.sim.vision.Observation`.
    occluder_borders: ``(left, right)`` pixel columns of every occluder region in the image.
    found: the landmark (its target or discs) is in the image at all.
    pixels: ``(n, 2)`` centroid ``(col, row)`` of each associated disc, whole or not (``nan`` if none).
    partial: ``(n,)`` a disc was associated with the point but is cut (border, occluder, shape).
    band_borders: the occluder borders in the rows of the visible discs, those ``d_occ`` uses.
    depth: ``(n,)`` depths (m) measured in the image (a marker's, from its size), else ``None``.
    """

    s: np.ndarray
    visible: np.ndarray
    d_occ: float
    occluder_borders: tuple[tuple[float, float], ...]
    found: bool
    pixels: np.ndarray
    partial: np.ndarray
    band_borders: tuple[tuple[float, float], ...] = ()
    depth: np.ndarray | None = None


_LUTS: dict[tuple, np.ndarray] = {}


def class_lut(style: RenderStyle, max_distance: float = 90.0) -> np.ndarray:
    """Class of every colour quantized to 5 bits per channel (index ``r5 << 10 | g5 << 5 | b5``)."""
    key = (style.background, style.target, style.occluder, style.point, max_distance)
    if key in _LUTS:
        return _LUTS[key]
    T, P = np.array(style.target, float), np.array(style.point, float)
    refs = [(style.background, C_BACKGROUND), (style.target, C_TARGET), (style.occluder, C_OCCLUDER)]
    refs += [(T + a * (P - T), C_POINT) for a in (0.25, 0.5, 0.75, 1.0)]
    colours = np.array([c for c, _ in refs], dtype=float)
    classes = np.array([k for _, k in refs], dtype=np.uint8)
    q = np.arange(32) * 8 + 4.0
    grid = np.stack(np.meshgrid(q, q, q, indexing="ij"), axis=-1).reshape(-1, 3)
    d2 = ((grid[:, None, :] - colours[None, :, :]) ** 2).sum(axis=-1)
    nearest = d2.argmin(axis=1)
    lut = np.where(d2[np.arange(grid.shape[0]), nearest] <= max_distance**2, classes[nearest], C_UNKNOWN).astype(np.uint8)
    _LUTS[key] = lut
    return lut


def classify(pixels: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Class of each pixel of an ``(..., 3)`` uint8 image."""
    key = pixels[..., 0] >> 3
    key = key.astype(np.uint16)
    key <<= 5
    key |= pixels[..., 1] >> 3
    key <<= 5
    key |= pixels[..., 2] >> 3
    return lut.take(key)


def _runs(mask: np.ndarray) -> list[tuple[float, float]]:
    """``(start, stop)`` of each run of True in a 1-D mask."""
    if not mask.any():
        return []
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return [(float(a), float(b)) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


def _gap(borders, lo: float, hi: float) -> float:
    """Column gap between ``[lo, hi]`` and the nearest of ``borders``: 0 if they overlap, ``inf`` if there is none."""
    best = math.inf
    for left, right in borders:
        best = min(best, max(left - hi, lo - right, 0.0))
    return best


def _coarse_segmentation(image: np.ndarray, lut: np.ndarray, S: int) -> tuple[np.ndarray, np.ndarray]:
    """Step 1, colour segmentation on every ``S``-th row: the occluder and landmark masks of those rows."""
    cls_sub = classify(image[::S], lut)
    return cls_sub == C_OCCLUDER, (cls_sub == C_TARGET) | (cls_sub == C_POINT)


def _landmark_box(landmark_sub: np.ndarray, S: int, H: int, W: int) -> tuple[int, int, int, int] | None:
    """Step 1, the landmark's box ``(r0, r1, c0, c1)`` in full-resolution pixels; ``None`` if it is not in the image.

    The margins cover the rows skipped by the coarse segmentation and the
    faint outer ring of the discs.
    """
    rows_any = np.flatnonzero(landmark_sub.any(axis=1))
    if rows_any.size == 0 or landmark_sub.sum() < 4:
        return None
    cols_any = np.flatnonzero(landmark_sub.any(axis=0))
    r0, r1 = max(int(rows_any[0]) * S - S - 3, 0), min(int(rows_any[-1]) * S + S + 4, H)
    c0, c1 = max(int(cols_any[0]) - 3, 0), min(int(cols_any[-1]) + 4, W)
    return r0, r1, c0, c1


def _disc_moments(win: np.ndarray, cls: np.ndarray, lab: np.ndarray, nb: int, style: RenderStyle):
    """Step 3, sub-pixel centroids: coverage-weighted area, centroid and roundness of each of the ``nb`` discs.

    Returns ``(A, cx, cy, roundness, support)`` (window pixels), ``support``
    labelling each disc's pixels of non-zero coverage over the component
    grown by one pixel.
    """
    T = np.array(style.target, dtype=np.float32)
    P = np.array(style.point, dtype=np.float32)
    dvec = (P - T) / float((P - T) @ (P - T))
    lab = lab.astype(np.uint16) if nb < 65535 else lab
    grown = _dilate(lab)  # the faint outer ring joins its disc
    ring = np.flatnonzero(grown)
    rr, cc = np.divmod(ring, grown.shape[1])
    alpha = (win[rr, cc].astype(np.float32) - T) @ dvec  # coverage read back from the colour
    alpha[~_LANDMARK_CLASS.take(cls[rr, cc])] = 0.0
    alpha[alpha < 0.03] = 0.0
    np.minimum(alpha, 1.0, out=alpha)
    sup = np.where(alpha > 0, grown.ravel()[ring], 0).astype(np.intp)
    a = alpha.astype(np.float64)
    x, y = cc + 0.5, rr + 0.5
    m = nb + 1
    A = np.bincount(sup, a, m)[1:]
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = np.bincount(sup, a * x, m)[1:] / A
        cy = np.bincount(sup, a * y, m)[1:] / A
        m2 = (np.bincount(sup, a * (x * x + y * y), m)[1:]) / A - cx * cx - cy * cy
        roundness = A / (2.0 * np.pi * m2)
    support = np.zeros_like(grown)
    support.ravel()[ring] = sup
    return A, cx, cy, roundness, support


def _cut_discs(support: np.ndarray, cls: np.ndarray, nb: int, box: tuple[int, int, int, int], H: int,
               W: int) -> np.ndarray:
    """Step 3, cut-disc rejection: ``(nb,)`` the disc touches an occluder, the background or the image border."""
    r0, r1, c0, c1 = box
    m = nb + 1
    touch = _dilate(support)
    cut = np.bincount(touch[_BAD_CLASS.take(cls)], minlength=m)[1:] > 0
    edges = []
    if r0 == 0:
        edges.append(support[0])
    if r1 == H:
        edges.append(support[-1])
    if c0 == 0:
        edges.append(support[:, 0])
    if c1 == W:
        edges.append(support[:, -1])
    for e in edges:
        cut |= np.bincount(e, minlength=m)[1:] > 0
    return cut


def _discs(image: np.ndarray, lut: np.ndarray, box: tuple[int, int, int, int], style: RenderStyle, min_roundness: float,
           min_area_px: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Steps 2-3: fine segmentation of the landmark's box, discs as 8-connected components, centroids, wholeness.

    Returns ``(blobs_px, whole, radius_px)``: ``(k, 2)`` centroids ``(col,
    row)`` in image pixels of the discs of at least ``min_area_px``, which
    of them are whole, and the radius of the largest whole disc (0 if none).
    """
    H, W = image.shape[:2]
    r0, r1, c0, c1 = box
    win = image[r0:r1, c0:c1]
    cls = classify(win, lut)
    lab, nb = ndimage.label(cls == C_POINT, structure=_EIGHT)
    if not nb:
        return np.zeros((0, 2)), np.zeros(0, dtype=bool), 0.0
    A, cx, cy, roundness, support = _disc_moments(win, cls, lab, nb, style)
    cut = _cut_discs(support, cls, nb, box, H, W)
    keep = A >= min_area_px
    whole = (~cut & (roundness >= min_roundness))[keep]
    blobs_px = np.stack([cx + c0, cy + r0], axis=-1)[keep]
    radius_px = float(np.sqrt(A[keep][whole].max() / np.pi)) if whole.any() else 0.0
    return blobs_px, whole, radius_px


def _associate_expected(blobs_px: np.ndarray, n: int, camera: PinholeCamera, expected,
                        gate_px: float | None) -> np.ndarray:
    """Step 4, association with the expected features: optimal assignment, nearest first, under a gating distance.

    Returns ``(n,)`` the disc of each point, -1 for none.
    """
    assign = np.full(n, -1)
    exp = np.asarray(expected, dtype=float).reshape(n, 2)
    known = np.isfinite(exp).all(axis=1)
    if not known.any():
        return assign
    exp_px = camera.to_pixels(np.where(np.isfinite(expected), expected, 0.0))
    dist = np.linalg.norm(exp_px[:, None, :] - blobs_px[None, :, :], axis=-1)
    dist[~known] = 1e9
    if gate_px is None:
        kp = exp_px[known]
        if kp.shape[0] > 1:
            dd = np.linalg.norm(kp[:, None] - kp[None], axis=-1)
            gate = max(0.5 * dd[~np.eye(kp.shape[0], dtype=bool)].min(), 3.0)
        else:
            gate = 10.0
    else:
        gate = float(gate_px)
    rows_i, cols_i = linear_sum_assignment(np.minimum(dist, 1e9))
    for i, j in zip(rows_i, cols_i):
        if dist[i, j] <= gate:
            assign[i] = j
    return assign


def _associate(blobs_px: np.ndarray, n: int, camera: PinholeCamera, layout: LandmarkLayout | None, expected,
               gate_px: float | None) -> np.ndarray:
    """Step 4, association of the discs with the landmark's points: ``(n,)`` the disc of each point, -1 for none.

    By the expected features when given; else by the grid's rows and columns
    when every point is seen (seen from the front, upright).
    """
    assign = np.full(n, -1)
    if not blobs_px.shape[0]:
        return assign
    if expected is not None:
        return _associate_expected(blobs_px, n, camera, expected, gate_px)
    if layout is not None and layout.grid is not None and blobs_px.shape[0] == n:
        nr, nc = layout.grid.shape
        by_row = np.argsort(blobs_px[:, 1], kind="stable")
        for g in range(nr):
            members = by_row[g * nc : (g + 1) * nc]
            members = members[np.argsort(blobs_px[members, 0], kind="stable")]
            assign[layout.grid[g]] = members
    elif n == 1 and blobs_px.shape[0] == 1:
        assign[0] = 0
    return assign


def _features(assign: np.ndarray, blobs_px: np.ndarray, whole: np.ndarray, camera: PinholeCamera):
    """Step 4's result per point: ``s``, ``pixels``, ``visible``, ``partial`` of :class:`ImageMeasurement`."""
    n = assign.size
    s, pixels, visible, partial = _nothing_seen(n)
    matched = assign >= 0
    pixels[matched] = blobs_px[assign[matched]]
    visible[matched] = whole[assign[matched]]
    partial[matched] = ~whole[assign[matched]]
    if visible.any():
        s_vis = camera.from_pixels(pixels[visible][None])[0]
        idx = np.flatnonzero(visible)
        s[2 * idx], s[2 * idx + 1] = s_vis[0::2], s_vis[1::2]
    return s, pixels, visible, partial


def _nothing_seen(n: int):
    """``(s, pixels, visible, partial)`` for no point seen."""
    return np.full(2 * n, np.nan), np.full((n, 2), np.nan), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)


def _d_occ(pixels: np.ndarray, visible: np.ndarray, radius_px: float, occ_sub: np.ndarray, S: int,
           any_occluder: bool) -> tuple[float, tuple[tuple[float, float], ...]]:
    """Step 5, occluder borders in the rows of the visible discs and ``d_occ``: ``(d_occ, band_borders)``."""
    if not visible.any():
        return 0.0, ()
    rows_v, cols_v = pixels[visible, 1], pixels[visible, 0]
    top, bottom = rows_v.min() - radius_px, rows_v.max() + radius_px
    k0 = int(math.floor(top / S))
    k1 = int(math.ceil(bottom / S))
    band = tuple(_runs(occ_sub[max(k0, 0) : max(k1 + 1, 0)].any(axis=0))) if any_occluder else ()
    return _gap(band, float(cols_v.min()), float(cols_v.max())), band


def extract(image: np.ndarray, n_points: int, camera: PinholeCamera, layout: LandmarkLayout | None = None,
            style: RenderStyle = RenderStyle(), expected=None, gate_px: float | None = None, row_step: int = 4,
            min_roundness: float = 0.8, min_area_px: float = 2.0) -> ImageMeasurement:
    """Features, visibility, occluder borders and ``d_occ`` from one RGB image (Fig. 5, steps of the module docstring).

    expected: ``(2n,)`` features where the points should roughly be (``nan``
    for unknown ones), to associate discs with points; without it the grid
    of ``layout`` orders them when all ``n_points`` discs are seen.
    gate_px: largest distance (pixels) between a disc and its expected
    position; default half the smallest distance between two expected
    positions, at least 3 px.
    """
    image = np.asarray(image)
    H, W = camera.height, camera.width
    if image.shape != (H, W, 3) or image.dtype != np.uint8:
        raise ValueError(f"image must be a ({H}, {W}, 3) uint8 array, got shape {image.shape} and dtype {image.dtype}")
    n = int(n_points)
    lut = class_lut(style)
    S = max(int(row_step), 1)
    occ_sub, landmark_sub = _coarse_segmentation(image, lut, S)
    occluder_borders = tuple(_runs(occ_sub.any(axis=0)))
    box = _landmark_box(landmark_sub, S, H, W)
    if box is None:
        s, pixels, visible, partial = _nothing_seen(n)
        return ImageMeasurement(s, visible, 0.0, occluder_borders, False, pixels, partial)
    blobs_px, whole, radius_px = _discs(image, lut, box, style, min_roundness, min_area_px)
    assign = _associate(blobs_px, n, camera, layout, expected, gate_px)
    s, pixels, visible, partial = _features(assign, blobs_px, whole, camera)
    d_occ, band = _d_occ(pixels, visible, radius_px, occ_sub, S, bool(occluder_borders))
    return ImageMeasurement(s, visible, d_occ, occluder_borders, True, pixels, partial, band)


def extract_marker(image: np.ndarray, marker: Marker, camera: PinholeCamera, style: RenderStyle = RenderStyle(),
                   row_step: int = 4) -> ImageMeasurement:
    """:func:`extract` for a landmark that is a fiducial marker: its 4 corners, seen together or not at all.

    A marker found within a pixel of an occluder (in the corners' rows) is cut: no corner is visible, all
    are ``partial`` (the detector decodes a marker whose border an occluder hides in part, and gives the
    occluder's edge as the marker's).

    The detector's pixels are OpenCV's (pixel ``j`` centred on ``j``), this module's are centred on
    ``j + 1/2``: the corners move by half a pixel, and the principal point is ``(W/2, H/2)`` here. The depths
    are the corners' from the marker's size (:func:`robot.fiducial.corner_depths`).
    """
    image = np.asarray(image)
    H, W = camera.height, camera.width
    if image.shape != (H, W, 3) or image.dtype != np.uint8:
        raise ValueError(f"image must be a ({H}, {W}, 3) uint8 array, got shape {image.shape} and dtype {image.dtype}")
    S = max(int(row_step), 1)
    # the occluder's colour within 50 (of 255): the marker's greys are 84 or more from it (90 lets some in)
    occ_sub, _ = _coarse_segmentation(image, class_lut(style, 50.0), S)
    borders = tuple(_runs(occ_sub.any(axis=0)))
    corners = detect_corners(grey(image), marker)
    s, pixels, visible, partial = _nothing_seen(4)
    if corners is None:
        return ImageMeasurement(s, visible, 0.0, borders, False, pixels, partial)
    pixels, visible = corners + 0.5, np.ones(4, dtype=bool)
    d_occ, band = _d_occ(pixels, visible, 0.0, occ_sub, S, bool(borders))
    if d_occ <= 1.0:  # an occluder at its edge: ArUco decodes a cut border, its quad's side the occluder's edge
        return ImageMeasurement(s, ~visible, 0.0, borders, True, pixels, visible, band)
    s = camera.from_pixels(pixels[None])[0]
    depth = corner_depths(pixels, marker.size, camera.focal_px, camera.focal_px, 0.5 * W, 0.5 * H)
    return ImageMeasurement(s, visible, d_occ, borders, True, pixels, partial, band, depth)


def observe_image(sensor: CameraSensor, world: World, landmark: Landmark, pose, theta: float, geometry: RobotGeometry,
                  step: int, rng: np.random.Generator | None = None, hidden: bool = False,
                  style: RenderStyle = RenderStyle(), expected=None, return_image: bool = False):
    """:meth:`robot.sim.vision.CameraSensor.observe` through a rendered image and :func:`extract` (or
    :func:`extract_marker`, for a marker).

    ``s_true``/``z_true`` are the geometric truth; ``s``, ``visible`` and
    ``d_occ`` come from the image (``s`` is ``nan`` for points not visible).
    No noise is added (``rng`` is unused): the pipeline's own error is the
    noise. A scheduled failure of ``sensor.failures``, or ``hidden``, gives
    an image in which nothing is found. ``expected`` (features) associates the
    discs with the points; default the exact projections, standing in for the
    tracker's prediction (used to associate, never as a measurement).
    With ``return_image``, returns ``(observation, image, measurement)``
    (``image`` is ``None`` when nothing was rendered).
    """
    exact = dataclasses.replace(sensor, feature_noise_px=0.0)
    geo = exact.observe(world, landmark, pose, theta, geometry, step, np.random.default_rng(0), hidden)
    n = landmark.n
    if geo.failure or hidden:
        obs = Observation(geo.s_true, geo.z_true, np.full(2 * n, np.nan), np.zeros(n, dtype=bool), 0.0, geo.failure)
        return (obs, None, None) if return_image else obs
    layout = layout_of(landmark)
    image = render(world, landmark, pose, theta, geometry, sensor.camera, style, layout)
    if landmark.marker is not None:
        meas = extract_marker(image, landmark.marker, sensor.camera, style)
    else:
        meas = extract(image, n, sensor.camera, layout, style, geo.s_true if expected is None else expected)
    obs = Observation(geo.s_true, geo.z_true, meas.s, meas.visible, meas.d_occ, geo.failure)
    return (obs, image, meas) if return_image else obs
