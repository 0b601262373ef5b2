"""Plots of runs, in the manner of the paper's Fig. 9: trajectories of all vehicles and the ball."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_trajectories(traj: dict[str, np.ndarray], path: Path, title: str = "") -> None:
    """3D view and top-down view of each (N, 4) [t, x, y, z] track; writes a PNG."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(12, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    for name, a in traj.items():
        if len(a) == 0:
            continue
        style = dict(lw=1.0, ls="--") if name == "ball" else dict(lw=1.5)
        ax3.plot(a[:, 1], a[:, 2], a[:, 3], label=name, **style)
        ax2.plot(a[:, 1], a[:, 2], label=name, **style)
        ax2.plot(a[0, 1], a[0, 2], "o", ms=4, color=ax2.lines[-1].get_color())
    ax3.set_xlabel("x (m, east)")
    ax3.set_ylabel("y (m, north)")
    ax3.set_zlabel("z (m, up)")
    ax2.set_xlabel("x (m, east)")
    ax2.set_ylabel("y (m, north)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_range(t: np.ndarray, ranges: dict[str, np.ndarray], path: Path, title: str = "",
               capture_t: float | None = None) -> None:
    """Ball range seen from the grabber's cameras over time (the paper's Fig. 9c)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, r in ranges.items():
        ax.plot(t, r, ".", ms=2, label=name)
    if capture_t is not None:
        ax.axvline(capture_t, color="k", ls="--", lw=1, label=f"capture at {capture_t:.1f} s")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("ball range from camera (m)")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
