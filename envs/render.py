"""Light matplotlib renderer for sixdof envs: a top view and a side view of vehicle, target and trajectory.

``render_mode="rgb_array"`` returns an ``(H, W, 3)`` uint8 frame; ``"human"`` draws the same figure in a
window (needs an interactive matplotlib backend). The task supplies a ``render_spec`` dict:

* ``frame``: ``"NED"`` (marine; the side view shows depth growing downwards) or ``"ENU"`` (quadcopter),
* ``extent``: half-width of the view around the target [m] (grows to keep the vehicle in view),
* ``title``: figure title, ``length``: drawn vehicle length [m].
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

__all__ = ["Renderer"]


class Renderer:
    """Draws frames for one env; create once, call :meth:`draw` per frame."""

    def __init__(self, spec: Mapping[str, Any], human: bool = False, size_px: tuple[int, int] = (640, 320)):
        import matplotlib

        if not human:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size_px[0] / 80, size_px[1] / 80), dpi=80)
            FigureCanvasAgg(self.fig)
        else:  # pragma: no cover - needs a display
            import matplotlib.pyplot as plt

            plt.ion()
            self.fig = plt.figure(figsize=(size_px[0] / 80, size_px[1] / 80), dpi=80)
        del matplotlib
        self.spec = dict(spec)
        self.human = human
        self.ax_top, self.ax_side = self.fig.subplots(1, 2)

    def draw(self, data: Mapping[str, np.ndarray], trajectory: np.ndarray) -> np.ndarray | None:
        """Draw vehicle ``data`` (position (3,), heading [rad] or attitude quaternion, target (3,)) and the path."""
        ned = self.spec.get("frame", "ENU") == "NED"
        pos = np.asarray(data["position"], dtype=float)
        target = np.asarray(data.get("target", pos), dtype=float)
        traj = np.asarray(trajectory, dtype=float).reshape(-1, 3)
        q = np.asarray(data.get("attitude", [1.0, 0.0, 0.0, 0.0]), dtype=float)
        w, x, y, z = q
        fwd = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])  # body x in world
        length = float(self.spec.get("length", 1.0))
        extent = float(self.spec.get("extent", 5.0))
        pts = np.vstack([traj, pos[None], target[None]])
        centre = 0.5 * (pts.max(0) + pts.min(0))
        half = max(extent, 0.6 * float(np.max(pts.max(0) - pts.min(0))))

        for ax, (i, j), labels in (
            (self.ax_top, (1, 0) if ned else (0, 1), ("East [m]", "North [m]") if ned else ("x [m]", "y [m]")),
            (self.ax_side, (0, 2), ("North [m]", "Depth [m]") if ned else ("x [m]", "z [m]")),
        ):
            ax.clear()
            if len(traj):
                ax.plot(traj[:, i], traj[:, j], "-", color="tab:blue", lw=1.0, label="trajectory")
            ax.plot(target[i], target[j], "x", color="tab:red", ms=9, mew=2, label="target")
            ax.plot(pos[i], pos[j], "o", color="k", ms=5)
            ax.plot([pos[i], pos[i] + length * fwd[i]], [pos[j], pos[j] + length * fwd[j]], "-", color="k", lw=2.5)
            ax.set_xlim(centre[i] - half, centre[i] + half)
            ax.set_ylim(centre[j] - half, centre[j] + half)
            ax.set_xlabel(labels[0])
            ax.set_ylabel(labels[1])
            ax.set_aspect("equal", adjustable="box")
            ax.grid(True, alpha=0.3)
        if ned:
            self.ax_side.invert_yaxis()  # depth grows downwards
        self.ax_top.legend(loc="upper right", fontsize=7)
        self.fig.suptitle(self.spec.get("title", ""), fontsize=10)
        self.fig.canvas.draw()
        if self.human:  # pragma: no cover - needs a display
            import matplotlib.pyplot as plt

            plt.pause(0.001)
            return None
        buf = np.asarray(self.fig.canvas.buffer_rgba())  # type: ignore[attr-defined]  # Agg canvas
        return np.ascontiguousarray(buf[:, :, :3])

    def close(self) -> None:
        if self.human:  # pragma: no cover
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig = None  # type: ignore[assignment]
