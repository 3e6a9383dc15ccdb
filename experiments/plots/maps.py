"""The floor-plane map every path figure is drawn on: obstacles, their envelopes, the landmark."""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Circle

from experiments.sim.scenario import Scenario
from robot.sim.world import CircularObstacle, Wall


def draw_map(ax, scenario: Scenario, envelopes: bool = True) -> None:
    """Obstacles (with the envelopes ``xi_-``, ``xi_0``, ``xi_+``) and the landmark, in the floor plane."""
    env = scenario.controller.control.collision
    r = scenario.robot.limits.radius
    for ob in scenario.scene.world.obstacles:
        if isinstance(ob, Wall):
            (x0, y0), (x1, y1) = ob.start, ob.end
            ax.plot([x0, x1], [y0, y1], color="k", lw=3, solid_capstyle="butt")
            if envelopes:
                d = np.array([x1 - x0, y1 - y0]) / np.hypot(x1 - x0, y1 - y0)
                nrm = np.array([-d[1], d[0]])
                t = np.linspace(0, 2 * np.pi, 120)
                for dist, style in ((env.minus, ":"), (env.zero, "--"), (env.plus, ":")):
                    rr = dist + r  # envelopes of the robot's centre
                    a, b = np.array([x0, y0]), np.array([x1, y1])
                    side = [a + rr * nrm, b + rr * nrm]
                    other = [b - rr * nrm, a - rr * nrm]
                    ang = np.arctan2(nrm[1], nrm[0])
                    capb = b[:, None] + rr * np.array([np.cos(ang - t / 2), np.sin(ang - t / 2)])
                    capa = a[:, None] + rr * np.array([np.cos(ang + np.pi - t / 2), np.sin(ang + np.pi - t / 2)])
                    pts = np.column_stack([np.array(side).T, capb, np.array(other).T, capa, side[0][:, None]])
                    ax.plot(*pts, style, color="tab:red", lw=0.8)
        elif isinstance(ob, CircularObstacle):
            ax.add_patch(Circle(ob.center, ob.radius, color="0.3"))
            if envelopes:
                for dist, style in ((env.minus, ":"), (env.zero, "--"), (env.plus, ":")):
                    t = np.linspace(0, 2 * np.pi, 120)
                    rr = ob.radius + dist + r
                    ax.plot(ob.center[0] + rr * np.cos(t), ob.center[1] + rr * np.sin(t), style, color="tab:red", lw=0.8)
    pts = scenario.scene.landmark.points
    ax.plot(pts[:, 0], pts[:, 1], "s", color="tab:green", ms=4, label="landmark")
