"""What the camera saw during a run: rendered frames with the image processing's output drawn over them.

:func:`frames_figure` draws a few frames of a closed-loop run (by default one
before the first loss, one in each loss window and one after the last), each
with the detected features (``+`` whole discs, ``x`` cut ones), the exact
projections (small circles) and the occluder borders (vertical lines: solid
for those in the rows of the landmark, which ``d_occ`` uses, dashed for the
others). :func:`animate` writes the same overlay as an animated GIF.

The frames are re-rendered from the logged poses (:func:`robot.sim.render.render`);
the discs are associated with the points by the logged true features. Steps
of a scheduled image-processing failure are drawn, marked as failed: the
controller got nothing from them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments.sim.metrics import loss_windows
from experiments.sim.runlog import RunLog
from experiments.sim.scenario import Scenario
from robot.sim.image_pipeline import ImageMeasurement, extract, extract_marker
from robot.sim.render import layout_of, render


def default_steps(log: RunLog) -> list[int]:
    """One step before the first loss, the middle of each loss window, one after the last; at most 6."""
    K = int(np.asarray(log["t"]).size)
    windows = loss_windows(log["visible"])
    if not windows:
        return sorted({0, K // 2, K - 1})
    steps = [max(windows[0][0] - 5, 0)]
    for start, length in windows:
        steps += [start + length // 2]
        if length > 20:  # also the start of the loss (a partial occlusion is visible there)
            steps.insert(-1, start + 3)
    steps.append(min(windows[-1][0] + windows[-1][1] + 10, K - 1))
    steps = sorted(dict.fromkeys(steps))
    return steps[:6]


def frame(scenario: Scenario, log: RunLog, k: int) -> tuple[np.ndarray, ImageMeasurement]:
    """The image at step ``k`` and what the image processing extracts from it."""
    cam = scenario.robot.camera.camera
    layout = layout_of(scenario.scene.landmark)
    image = render(scenario.scene.world, scenario.scene.landmark, log["pose"][k], float(log["theta"][k]),
                   scenario.robot.geometry, cam, layout=layout)
    s_true = np.asarray(log["s"][k], dtype=float)
    if scenario.scene.landmark.marker is not None:  # a fiducial: its detector's corners
        return image, extract_marker(image, scenario.scene.landmark.marker, cam)
    meas = extract(image, scenario.scene.landmark.n, cam, layout, expected=s_true)
    return image, meas


def _overlay(ax, scenario: Scenario, log: RunLog, k: int, image: np.ndarray, meas: ImageMeasurement):
    cam = scenario.robot.camera.camera
    artists = [ax.imshow(image, interpolation="nearest")]
    s_true = np.asarray(log["s"][k], dtype=float)
    ok = np.isfinite(s_true)
    if ok.all():
        px = cam.to_pixels(s_true)
        artists += ax.plot(px[:, 0], px[:, 1], "o", ms=5, mfc="none", mec="yellow", mew=0.8, label="exact projection")
    vis, part = meas.visible, meas.partial
    if vis.any():
        artists += ax.plot(meas.pixels[vis, 0], meas.pixels[vis, 1], "+", color="lime", ms=9, mew=1.4, label="feature (whole disc)")
    if part.any():
        artists += ax.plot(meas.pixels[part, 0], meas.pixels[part, 1], "x", color="orange", ms=8, mew=1.4, label="cut disc (not visible)")
    band = set(meas.band_borders)
    for left, right in meas.occluder_borders:
        style = "-" if (left, right) in band else "--"
        for c in (left, right):
            artists.append(ax.axvline(c, color="magenta", ls=style, lw=1.0))
    for left, right in meas.band_borders:
        if (left, right) not in set(meas.occluder_borders):
            for c in (left, right):
                artists.append(ax.axvline(c, color="magenta", ls="-", lw=1.0))
    failed = bool(np.asarray(log["failure"])[k]) if "failure" in log.arrays else False
    t = float(log["t"][k])
    d = meas.d_occ
    title = f"step {k}, t = {t:.2f} s: {int(vis.sum())}/{vis.size} seen, d_occ = {'inf' if not np.isfinite(d) else f'{d:.0f}'} px"
    if failed:
        title += " (image processing failed)"
    ax.set_title(title, fontsize=8)
    ax.set_xlim(0, cam.width)
    ax.set_ylim(cam.height, 0)
    ax.set_xticks([])
    ax.set_yticks([])
    return artists


def frames_figure(scenario: Scenario, log: RunLog, steps=None, out: Path = Path("frames")) -> list[Path]:
    """A grid of rendered frames at ``steps`` (default :func:`default_steps`), written as ``out``.png and .pdf."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    steps = default_steps(log) if steps is None else [int(k) for k in steps]
    n = len(steps)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.7 * nrow), squeeze=False)
    for ax, k in zip(axes.ravel(), steps):
        image, meas = frame(scenario, log, k)
        _overlay(ax, scenario, log, k, image, meas)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    seen = {}
    for ax in axes.ravel()[:n]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=len(seen), fontsize=8, frameon=False)
    fig.suptitle(f"{log.scenario} / {log.estimator}: what the camera sees", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    paths = [out.with_suffix(".png"), out.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, dpi=130)
    plt.close(fig)
    return paths


def animate(scenario: Scenario, log: RunLog, out_path: Path, every: int = 5, fps: int = 10) -> Path | None:
    """An animated GIF of every ``every``-th frame with the overlay; ``None`` if pillow is missing."""
    try:
        import PIL  # noqa: F401
    except ImportError:
        return None
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    steps = list(range(0, int(np.asarray(log["t"]).size), max(int(every), 1)))
    fig, ax = plt.subplots(figsize=(4.0, 3.2))

    def draw(k):
        ax.clear()
        image, meas = frame(scenario, log, k)
        return _overlay(ax, scenario, log, k, image, meas)

    anim = FuncAnimation(fig, draw, frames=steps, blit=False)
    out_path = Path(out_path).with_suffix(".gif")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(out_path, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return out_path
