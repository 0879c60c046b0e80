"""Top-down rendering: the road around the ego, the cars, and the planned trajectory.

Frames are drawn with matplotlib on an off-screen canvas (no display needed) and returned as
RGB arrays; ``human`` mode shows them in a window. The view follows the ego, rotated so that it
drives upwards.
"""

from __future__ import annotations

import numpy as np

from envs.units import MPH


class TopDownRenderer:
    """Draws frames from ``behind`` to ``ahead`` metres around the ego."""

    def __init__(self, road, config: dict, behind: float = 30.0, ahead: float = 70.0,
                 half_width: float = 22.0, height_px: int = 600) -> None:
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.road = road
        self.behind, self.ahead, self.half_width = behind, ahead, half_width
        self.view = behind + ahead
        self.v_limit = float(config["road"]["speed_limit_mph"]) * MPH
        width_px = int(round(height_px * 2 * half_width / (behind + ahead) / 8)) * 8
        self.fig = Figure(figsize=(width_px / 80, height_px / 80), dpi=80)
        self.canvas = FigureCanvasAgg(self.fig)
        self.fig.patch.set_facecolor("#5d7a4a")  # verge
        self.ax = self.fig.add_axes([0, 0, 1, 1])
        self._window = None

    def _to_view(self, x, y, cx, cy, heading):
        """Map points in the ego-centred frame, rotated so the ego drives up the screen."""
        c, s = np.cos(np.pi / 2 - heading), np.sin(np.pi / 2 - heading)
        dx, dy = np.asarray(x) - cx, np.asarray(y) - cy
        return c * dx - s * dy, s * dx + c * dy

    def _box(self, x, y, yaw, length, width, cx, cy, heading):
        corners = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]])
        lx, ly = corners[:, 0] * length, corners[:, 1] * width
        px = x + lx * np.cos(yaw) - ly * np.sin(yaw)
        py = y + lx * np.sin(yaw) + ly * np.cos(yaw)
        return self._to_view(px, py, cx, cy, heading)

    def draw_snapshot(self, ego: dict, others: dict, path_xy: np.ndarray | None = None,
                      text: str = "") -> np.ndarray:
        """A frame from poses: ``ego`` (x, y, yaw, s, length, width), ``others`` arrays."""
        ax, road = self.ax, self.road
        ax.clear()
        cx, cy, heading = ego["x"], ego["y"], ego["yaw"]
        s = ego["s"] + np.linspace(-self.view, self.view, 200)
        inner = self._to_view(*road.to_xy(s, 0.0), cx, cy, heading)
        outer = self._to_view(*road.to_xy(s[::-1], road.width), cx, cy, heading)
        ax.fill(np.concatenate([inner[0], outer[0]]), np.concatenate([inner[1], outer[1]]), color="#3a3a3a", lw=0)
        for d, style, colour in ((0.0, "-", "#f2c200"), (road.width, "-", "white")):
            ax.plot(*self._to_view(*road.to_xy(s, d), cx, cy, heading), style, color=colour, lw=2)
        for lane in range(1, road.lanes):
            ax.plot(*self._to_view(*road.to_xy(s, lane * road.lane_width), cx, cy, heading),
                    "--", color="white", lw=1, dashes=(6, 6))
        if path_xy is not None and len(path_xy):
            ax.plot(*self._to_view(path_xy[:, 0], path_xy[:, 1], cx, cy, heading), color="#3ddc84", lw=1.5)
        near = np.hypot(others["x"] - cx, others["y"] - cy) < self.view * 1.5
        for k in np.flatnonzero(near):
            bx, by = self._box(others["x"][k], others["y"][k], others["yaw"][k], others["length"][k],
                               others["width"][k], cx, cy, heading)
            ax.fill(bx, by, color="#4a90d9", ec="white", lw=0.5)
        bx, by = self._box(cx, cy, heading, ego["length"], ego["width"], cx, cy, heading)
        ax.fill(bx, by, color="#3ddc84", ec="white", lw=0.8)
        ax.set_xlim(-self.half_width, self.half_width)
        ax.set_ylim(-self.behind, self.ahead)
        ax.set_aspect("equal")
        ax.set_axis_off()
        if text:
            ax.text(0.02, 0.98, text, transform=ax.transAxes, va="top", color="white", family="monospace", fontsize=9)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def draw(self, world) -> np.ndarray:
        """A frame of the world as it is now, with the committed path ahead."""
        tr = world.traffic
        x, y, yaw = world.traffic_poses()
        ego = {"x": world.x, "y": world.y, "yaw": world.yaw, "s": world.s,
               "length": world.ego_length, "width": world.ego_width}
        on_road = ~tr.parked  # the cars waiting for an on-ramp are off the map
        others = {"x": x[on_road], "y": y[on_road], "yaw": yaw[on_road], "length": tr.length[on_road],
                  "width": tr.width[on_road]}
        text = f"t {world.time:6.1f} s   {world.speed / MPH:5.1f} mph   lane {int(world.road.lane_of(world.d))}"
        return self.draw_snapshot(ego, others, world.pending()[:, :2], text)

    def show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt
        if self._window is None:
            plt.ion()
            plt.figure("HighwayLoop-v0")
            self._window = plt.imshow(frame)
            plt.axis("off")
        else:
            self._window.set_data(frame)
        plt.pause(0.001)

    def close(self) -> None:
        self.fig.clear()
        self._window = None
