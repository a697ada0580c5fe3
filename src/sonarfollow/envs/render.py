"""Top-down drawing of the world with matplotlib: ``rgb_array`` headless (Agg), ``human`` in a
window when a display is available."""

from __future__ import annotations

import math

import numpy as np

VIEW_M = 2.5
"""Half-width of the view around the follower [m]."""


def _box(pose, length, width):
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    pts = [(-length / 2, -width / 2), (length / 2, -width / 2), (length / 2, width / 2), (-length / 2, width / 2)]
    return [(x + c * px - s * py, y + s * px + c * py) for px, py in pts]


class Renderer:
    def __init__(self, mode: str, size_px: int = 400):
        import matplotlib

        self.window = mode == "human" and matplotlib.get_backend().lower() != "agg"
        if mode == "human" and not self.window:  # no display: draw off-screen, show nothing
            from gymnasium import logger

            logger.warn("render_mode='human' has no display (matplotlib backend Agg): frames are drawn "
                        "off-screen and not shown; use render_mode='rgb_array' to get them")
        if not self.window:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size_px / 100, size_px / 100), dpi=100)
            FigureCanvasAgg(self.fig)
        else:
            import matplotlib.pyplot as plt

            plt.ion()
            self.fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
        self.mode = mode
        self.ax = self.fig.add_axes((0, 0, 1, 1))

    def draw(self, world):
        from matplotlib.patches import Polygon, Wedge

        ax = self.ax
        ax.clear()
        cfg = world.cfg
        fx, fy, fth = world.follower_pose()
        ax.set_xlim(fx - VIEW_M, fx + VIEW_M)
        ax.set_ylim(fy - VIEW_M, fy + VIEW_M)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        for i, colour in ((0, "tab:orange"), (1, "tab:purple")):
            sx, sy, yaw = world.sonar.sensor_pose(world.body, i)
            half = cfg.sonar.cone_deg / 2
            ax.add_patch(Wedge((sx, sy), cfg.sonar.max_range_m, math.degrees(yaw) - half,
                               math.degrees(yaw) + half, alpha=0.12, color=colour))
        ax.add_patch(Polygon(_box(world.follower_pose(), cfg.robot.length_m, cfg.robot.width_m), color="tab:blue"))
        ax.add_patch(Polygon(_box(world.leader_pose(), cfg.leader.length_m, cfg.leader.width_m), color="tab:red"))
        for sh in world.space.static_body.shapes:
            if hasattr(sh, "a"):
                ax.plot([sh.a.x, sh.b.x], [sh.a.y, sh.b.y], color="k")
            else:
                ax.add_patch(Polygon([tuple(v) for v in sh.get_vertices()], color="grey"))
        ax.text(0.02, 0.97, f"t={world.t:5.2f}s  gap={world.gap_m():.2f} m  {world.scenario.name}",
                transform=ax.transAxes, va="top", family="monospace")
        self.fig.canvas.draw()
        if self.mode == "rgb_array":
            buf = np.asarray(self.fig.canvas.buffer_rgba())
            return buf[:, :, :3].copy()
        if self.window:
            self.fig.canvas.flush_events()
        return None

    def close(self):
        if self.window:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
