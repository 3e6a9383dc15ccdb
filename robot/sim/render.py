"""A synthetic camera image of the scene: what the image processing of Fig. 5 would be given.

Everything in the scene is a vertical prism (walls, cylinders) or lies on a
vertical plane (the landmark's target), and the camera's optical axis is
horizontal. A pixel column is a vertical fan of rays sharing one horizontal
direction ``h(col) = z_C + (y/z)(col) y_C``, so every object meets a column at
one depth ``t(col)`` (the depth along the optical axis, ``z_C``) over one
height interval, hence over one interval of rows. The renderer computes, per
column, each object's depth and row interval (a few vectors of 640), then
paints the intervals from far to near (painter's algorithm per column: the
nearest surface wins at every pixel). Pixels are sampled at their centres:
object edges are hard, so an occluder border sits within half a pixel of its
geometric column.

The landmark's points are drawn as discs of the point colour, of physical
radius ``style.point_radius`` drawn at the depth of the point: in the image a
circle of radius ``focal_px r / z`` centred on the point's exact projection
(a sphere-like marker, not the perspective ellipse of a printed disc, whose
centre would be biased off the projection of its centre). Their edges are
anti-aliased (coverage ``clip(R + 1/2 - d, 0, 1)`` blended into the colour
underneath), which is what lets the image processing find sub-pixel
centroids. A disc pixel is hidden where an obstacle nearer than the point
covers it.

A landmark with a fiducial marker (:mod:`robot.fiducial`) is drawn instead as the marker's black
and white cells on its target, whose white margin is the marker's quiet zone: over the marker's
image footprint, every pixel showing the target is cast back onto the marker's plane (its ray met
with the plane, inverse mapping) and takes the colour of the cell it lands in, at the cells' black length down each
of ``supersample`` sub-columns of a pixel (anti-aliased, so a detector finds sub-pixel corners). No disc is
drawn then.

Pixel conventions are those of :class:`robot.camera.PinholeCamera`: pixel
``(row i, column j)`` covers ``[j, j + 1) x [i, i + 1)`` of the continuous
coordinates of :meth:`~robot.camera.PinholeCamera.to_pixels`; its centre is
``(j + 1/2, i + 1/2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.camera import PinholeCamera
from robot.geometry import RobotGeometry
from robot.landmark import Landmark, camera_coordinates, camera_frame
from robot.sim.world import World, segment_depths

#: Class labels of a rendered pixel (before the discs are drawn).
BACKGROUND, TARGET, OCCLUDER = 0, 1, 2


@dataclass(frozen=True)
class RenderStyle:
    """Colours (RGB uint8; ``marker``: a fiducial's black cells), the discs' physical radius and the target's margin (metres)."""

    background: tuple[int, int, int] = (118, 140, 118)
    target: tuple[int, int, int] = (240, 240, 232)
    point: tuple[int, int, int] = (200, 24, 24)
    occluder: tuple[int, int, int] = (40, 56, 150)
    marker: tuple[int, int, int] = (16, 16, 16)
    point_radius: float = 0.025
    target_margin: float = 0.08

    def __post_init__(self) -> None:
        for name in ("background", "target", "point", "occluder", "marker"):
            c = tuple(int(v) for v in getattr(self, name))
            if len(c) != 3 or not all(0 <= v <= 255 for v in c):
                raise ValueError(f"{name} must be an RGB triple of 0..255, got {name} = {getattr(self, name)!r}")
            object.__setattr__(self, name, c)
        if not self.point_radius > 0:
            raise ValueError(f"point_radius must be > 0 metres, got point_radius = {self.point_radius!r}")
        if not self.target_margin >= 0:
            raise ValueError(f"target_margin must be >= 0 metres, got target_margin = {self.target_margin!r}")

    @property
    def palette(self) -> np.ndarray:
        """Colours indexed by :data:`BACKGROUND`, :data:`TARGET`, :data:`OCCLUDER`."""
        return np.array([self.background, self.target, self.occluder], dtype=np.uint8)


@dataclass(frozen=True)
class LandmarkLayout:
    """The landmark's plane and grid, as the renderer and the image processing need them.

    The plane is vertical, through ``origin`` (floor point), with horizontal
    unit ``tangent`` and ``normal`` (the side the landmark faces). ``u`` is the
    coordinate along ``tangent``; ``u_range``/``height_range`` bound the
    points; the target spans them plus ``margin``. ``grid`` (``rows x cols``
    point indices, top row first, left to right as seen from the front) is
    set when the points form a full grid, else ``None``.
    """

    origin: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    u_range: tuple[float, float]
    height_range: tuple[float, float]
    grid: np.ndarray | None
    n: int

    def target_segment(self, margin: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The target as a vertical rectangle: floor end points and its height interval."""
        a = self.origin + (self.u_range[0] - margin) * self.tangent
        b = self.origin + (self.u_range[1] + margin) * self.tangent
        return a, b, self.height_range[0] - margin, self.height_range[1] + margin


_LAYOUTS: dict[bytes, LandmarkLayout] = {}


def layout_of(landmark: Landmark, facing=None) -> LandmarkLayout:
    """The vertical plane through the landmark's points (least squares on their floor projections).

    ``facing``: a floor point the landmark faces (sets the sign of the normal
    and so what "left" means for :attr:`LandmarkLayout.grid`); default the
    world origin. Points all on one vertical line get a plane facing ``facing``.
    """
    facing = np.zeros(2) if facing is None else np.asarray(facing, dtype=float)
    key = landmark.points.tobytes() + facing.tobytes()
    if key in _LAYOUTS:
        return _LAYOUTS[key]
    pts = np.asarray(landmark.points, dtype=float)
    xy = pts[:, :2]
    origin = xy.mean(axis=0)
    d = xy - origin
    if landmark.n > 1 and np.linalg.norm(d, axis=1).max() > 1e-9:
        _, _, vt = np.linalg.svd(d, full_matrices=False)
        tangent = vt[0]
        normal = np.array([-tangent[1], tangent[0]])
    else:
        normal = facing - origin
        normal = normal / np.linalg.norm(normal) if np.linalg.norm(normal) > 0 else np.array([-1.0, 0.0])
    if normal @ (facing - origin) < 0:
        normal = -normal
    # a viewer in front looks along -normal; its left is rot90(-normal) = (n_y, -n_x)
    left = np.array([normal[1], -normal[0]])
    tangent = -left  # u grows to the right as seen from the front
    u = d @ tangent
    h = pts[:, 2]
    grid = None
    hs = np.unique(np.round(h, 6))
    us = np.unique(np.round(u, 6))
    if hs.size * us.size == landmark.n:
        order = np.lexsort((u, -h))  # top row first, then left to right
        grid = order.reshape(hs.size, us.size)
        if not (np.allclose(h[grid], h[grid][:, :1], atol=1e-6) and np.allclose(u[grid], u[grid][:1, :], atol=1e-6)):
            grid = None
    layout = LandmarkLayout(origin, tangent, normal, (float(u.min()), float(u.max())), (float(h.min()), float(h.max())),
                            grid, landmark.n)
    if len(_LAYOUTS) > 64:
        _LAYOUTS.clear()
    _LAYOUTS[key] = layout
    return layout


@dataclass(frozen=True)
class SceneColumns:
    """Per-column description of the scene: one row per object.

    depth ``(m, W)`` (inf where the column misses the object), rows
    ``[r0, r1)`` ``(m, W)`` covered, class label ``(m,)``; object 0 is the
    target, then the obstacles in the order of ``world.obstacles``.
    """

    depth: np.ndarray
    r0: np.ndarray
    r1: np.ndarray
    label: np.ndarray


def scene_columns(world: World, layout: LandmarkLayout, frame, camera_height: float, camera: PinholeCamera,
                  margin: float) -> SceneColumns:
    """Depth and covered rows of every object in every column (see the module docstring)."""
    centre, z_c, y_c = frame
    W, H, F = camera.width, camera.height, camera.focal_px
    yn = camera.column_slope(np.arange(W) + 0.5)  # y/z of each column's centre
    h = z_c[:, None] + yn[None, :] * y_c[:, None]  # (2, W): horizontal ray direction per unit depth
    c = centre[:2]
    a, b, lo, hi = layout.target_segment(margin)
    objects = [(segment_depths(c, h, a, b), lo, hi, TARGET)]
    for ob in world.obstacles:
        objects.append((ob.column_depths(c, h), 0.0, ob.height, OCCLUDER))
    depth = np.stack([o[0] for o in objects])
    zlo = np.array([o[1] for o in objects])[:, None]
    zhi = np.array([o[2] for o in objects])[:, None]
    finite = np.isfinite(depth)
    td = np.where(finite, depth, 1.0)
    # pixel i is covered iff its centre row i + 1/2 lies in [top, bottom]
    top = 0.5 * H + F * (camera_height - zhi) / td
    bottom = 0.5 * H + F * (camera_height - zlo) / td
    r0 = np.clip(np.ceil(top - 0.5), 0, H)
    r1 = np.clip(np.floor(bottom - 0.5) + 1, 0, H)
    r0 = np.where(finite, r0, 0).astype(np.int16)
    r1 = np.where(finite, np.maximum(r1, r0), 0).astype(np.int16)
    return SceneColumns(depth, r0, r1, np.array([o[3] for o in objects], dtype=np.uint8))


def paint_labels(cols: SceneColumns, height: int) -> np.ndarray:
    """Class label per pixel ``(H, W)`` uint8: the nearest object covering it, far to near per column."""
    m, W = cols.depth.shape
    key = np.where(np.isfinite(cols.depth), cols.depth, np.inf)
    order = np.argsort(-key, axis=0, kind="stable")  # misses (-inf) first (they paint nothing), then far to near
    idx = np.arange(W)
    labels = np.zeros((height, W), dtype=np.uint8)
    rows = np.arange(height, dtype=np.int16)[:, None]
    for level in range(m):
        k = order[level]
        r0, r1 = cols.r0[k, idx], cols.r1[k, idx]
        used = np.flatnonzero(r1 > r0)
        if used.size == 0:
            continue
        sl = slice(int(used[0]), int(used[-1]) + 1)  # only the columns this level paints
        r0, r1, lab = r0[sl], r1[sl], cols.label[k[sl]]
        rs = slice(int(r0[r1 > r0].min()), int(r1.max()))
        rr = rows[rs]
        mask = (rr >= r0) & (rr < r1)
        np.copyto(labels[rs, sl], np.broadcast_to(lab, mask.shape), where=mask)
    return labels


def disc_alpha(cols: SceneColumns, centres_px: np.ndarray, depths: np.ndarray, radii_px: np.ndarray,
               width: int, height: int):
    """Coverage of every disc's pixels: flat pixel indices ``(N,)`` and anti-aliased coverage ``(N,)``.

    Coverage is ``clip(R + 1/2 - d, 0, 1)`` (``d`` from the pixel centre to the
    disc centre), 0 where an obstacle nearer than the point covers the pixel;
    where discs overlap the larger coverage wins. All discs at once, in one
    window of the largest disc's size.
    """
    ok = (depths > 0) & np.isfinite(centres_px).all(axis=1) & np.isfinite(radii_px)
    if not ok.any():
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.float32)
    c, z, R = centres_px[ok], depths[ok], radii_px[ok]
    reach = int(np.ceil(R.max() + 1.0))
    off = np.arange(-reach, reach + 1)
    j = np.floor(c[:, 0]).astype(np.intp)[:, None] + off  # (k, w) columns of each window
    i = np.floor(c[:, 1]).astype(np.intp)[:, None] + off  # (k, w) rows
    dx = (j + 0.5) - c[:, :1]
    dy = (i + 0.5) - c[:, 1:]
    alpha = np.clip(R[:, None, None] + 0.5 - np.sqrt(dy[:, :, None] ** 2 + dx[:, None, :] ** 2), 0.0, 1.0)
    inside = ((i >= 0) & (i < height))[:, :, None] & ((j >= 0) & (j < width))[:, None, :]
    alpha = np.where(inside, alpha, 0.0)
    jc = np.clip(j, 0, width - 1)
    for k in np.flatnonzero(cols.label == OCCLUDER):
        near = cols.depth[k, jc] < z[:, None]  # (k, w)
        cover = near[:, None, :] & (i[:, :, None] >= cols.r0[k, jc][:, None, :]) & (i[:, :, None] < cols.r1[k, jc][:, None, :])
        alpha[cover] = 0.0
    keep = alpha > 0
    flat = (i[:, :, None] * width + j[:, None, :])[keep]
    a = alpha[keep].astype(np.float32)
    ci, cj = i[:, reach], j[:, reach]
    near = (np.abs(ci[:, None] - ci[None, :]) <= 2 * reach) & (np.abs(cj[:, None] - cj[None, :]) <= 2 * reach)
    if flat.size and near.sum() > near.shape[0]:  # windows overlap: where discs do, keep the largest coverage
        order = np.lexsort((-a, flat))
        flat, a = flat[order], a[order]
        first = np.r_[True, flat[1:] != flat[:-1]]
        flat, a = flat[first], a[first]
    return flat, a


def draw_discs(pixels: np.ndarray, flat: np.ndarray, alpha: np.ndarray, colour) -> None:
    """Blend ``colour`` into ``pixels`` (``(H W, C)`` uint8, C >= 3) at ``flat`` with coverage ``alpha``, in place."""
    if flat.size == 0:
        return
    colour = np.asarray(colour, dtype=np.float32)
    under = pixels[flat, :3].astype(np.float32)
    pixels[flat, :3] = np.rint(under + alpha[:, None] * (colour - under)).astype(np.uint8)


def render(world: World, landmark: Landmark, pose, theta, geometry: RobotGeometry, camera: PinholeCamera,
           style: RenderStyle = RenderStyle(), layout: LandmarkLayout | None = None) -> np.ndarray:
    """The camera image ``(H, W, 3)`` uint8 at robot pose ``pose`` and pan angle ``theta``."""
    image, _ = render_with_labels(world, landmark, pose, theta, geometry, camera, style, layout)
    return image


def render_with_labels(world: World, landmark: Landmark, pose, theta, geometry: RobotGeometry, camera: PinholeCamera,
                       style: RenderStyle = RenderStyle(), layout: LandmarkLayout | None = None):
    """:func:`render` and the class label of every pixel before the discs (:data:`BACKGROUND`, ...)."""
    pose = np.asarray(pose, dtype=float)
    layout = layout_of(landmark) if layout is None else layout
    frame = camera_frame(pose, theta, geometry)
    W, H = camera.width, camera.height
    cols = scene_columns(world, layout, frame, geometry.camera_height, camera, style.target_margin)
    labels = paint_labels(cols, H)
    # colour through a 32-bit palette (one gather per pixel); the RGB image is a view of the RGBA buffer
    rgba = _palette32(style).take(labels).view(np.uint8).reshape(H * W, 4)
    cam = camera_coordinates(landmark.points, pose, theta, geometry)
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        # the physical sensor's pinhole straight in pixels (focal_px y / z), kept apart from the model's features then
        # pixels (image_features, pixel_coordinates), which round differently: the drawn images stay bit for bit
        centres = np.stack([0.5 * W - camera.focal_px * cam[:, 1] / z, 0.5 * H + camera.focal_px * cam[:, 0] / z], axis=-1)
        radii = camera.focal_px * style.point_radius / z
    if landmark.marker is not None:
        draw_marker(rgba, labels, landmark, frame, geometry.camera_height, camera, style, centres[z > 0])
        return rgba.reshape(H, W, 4)[..., :3], labels
    flat, alpha = disc_alpha(cols, centres, z, radii, W, H)
    draw_discs(rgba, flat, alpha, style.point)
    return rgba.reshape(H, W, 4)[..., :3], labels


def marker_coverage(landmark: Landmark, frame, camera_height: float, camera: PinholeCamera, rows: np.ndarray,
                    cols: np.ndarray, supersample: int = 8) -> np.ndarray:
    """Fraction of each pixel ``(len(rows), len(cols))`` that shows the marker's black cells (if the target is seen there).

    Inverse mapping: the ray of each of ``supersample`` sub-columns ``col + a`` of a pixel meets the marker's
    vertical plane at depth ``t`` (horizontally ``c + t h(col + a)``), at ``u`` cells from the top-left corner
    along the top edge; down that vertical line the pixel's rows ``[row, row + 1)`` span the heights
    ``camera_height - t (row - H/2) / focal_px``, and the black length of that cell column between them is
    exact (its running sum of black cells). Exact vertically, ``supersample`` samples across.
    """
    from robot.fiducial import marker_cells

    black = marker_cells(landmark.marker).astype(float)
    N, size = black.shape[0], landmark.marker.size
    cum = np.vstack([np.zeros((1, N)), np.cumsum(black, axis=0)])  # (N + 1, N): black cells above each row edge
    centre, z_c, y_c = frame
    tl, tr = landmark.points[0], landmark.points[1]
    e_u = (tr[:2] - tl[:2]) / size  # along the top edge, left to right as seen facing the marker
    nrm = np.array([-e_u[1], e_u[0]])
    x = cols[:, None] + (np.arange(supersample) + 0.5)[None, :] / supersample  # (w, S) sub-column centres
    h = z_c[None, None, :] + camera.column_slope(x)[..., None] * y_c[None, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((tl[:2] - centre[:2]) @ nrm) / (h @ nrm)  # (w, S) depth of the plane along each sub-column's ray
        u = (centre[:2] + t[..., None] * h - tl[:2]) @ e_u * (N / size)
    cj = np.floor(u)
    ok = np.isfinite(t) & (t > 0) & (cj >= 0) & (cj < N)
    cj = np.where(ok, cj, 0).astype(np.intp)
    t = np.where(ok, t, 1.0)
    edges = np.arange(rows[0], rows[-1] + 2, dtype=float)  # the pixels' row edges
    down = np.clip((tl[2] - camera_height + camera.row_slope(edges)[:, None, None] * t)
                   * (N / size), 0.0, N)  # (h + 1, w, S) cells below the top edge
    ci = np.minimum(down.astype(np.intp), N - 1)
    run = cum[ci, cj[None]] + (down - ci) * black[ci, cj[None]]  # black length from the top edge down to each edge
    span = (t / camera.focal_px) * (N / size)  # cells one pixel row spans
    return np.where(ok[None], (run[1:] - run[:-1]) / span[None], 0.0).mean(axis=2)


def draw_marker(rgba: np.ndarray, labels: np.ndarray, landmark: Landmark, frame, camera_height: float,
                camera: PinholeCamera, style: RenderStyle, corners_px: np.ndarray, supersample: int = 8) -> None:
    """Paint the marker's black cells over the target pixels of its footprint in ``rgba`` ``(H W, 4)``, in place."""
    W, H = camera.width, camera.height
    if corners_px.shape[0] < 4:  # a corner at or behind the camera: the marker is not drawn
        return
    c0, c1 = max(int(np.floor(corners_px[:, 0].min())), 0), min(int(np.ceil(corners_px[:, 0].max())) + 1, W)
    r0, r1 = max(int(np.floor(corners_px[:, 1].min())), 0), min(int(np.ceil(corners_px[:, 1].max())) + 1, H)
    if c1 <= c0 or r1 <= r0:
        return
    seen = labels[r0:r1, c0:c1] == TARGET
    if not seen.any():
        return
    a = marker_coverage(landmark, frame, camera_height, camera, np.arange(r0, r1), np.arange(c0, c1), supersample)
    a = np.where(seen, a, 0.0).astype(np.float32)
    idx = (np.arange(r0, r1)[:, None] * W + np.arange(c0, c1)[None, :])[a > 0]
    draw_discs(rgba, idx, a[a > 0], style.marker)


_PALETTES: dict[tuple, np.ndarray] = {}


def _palette32(style: RenderStyle) -> np.ndarray:
    key = (style.background, style.target, style.occluder)
    if key not in _PALETTES:
        p = np.zeros((3, 4), dtype=np.uint8)
        p[:, :3] = style.palette
        p[:, 3] = 255
        _PALETTES[key] = p.view(np.uint32).ravel()
    return _PALETTES[key]
