"""A headless picture of a projection: reference vs simulated skeletons side by side over time (matplotlib Agg).

Each panel is one moment, seen from the side (the clip's initial left, X, looks into the page), the reference in
grey and the simulation in colour, the floor as a line; a strip of panels from start to end lets a person check
a rollout by eye (stance, flight height, drift, falls) without a display.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from simdiff.physics.wind import canonical_axes  # noqa: E402
from simdiff.skeleton import FPS, KINEMATIC_CHAINS  # noqa: E402


def _side_view(joints: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """(T, 22, 2): horizontal position along the clip's initial facing, and height."""
    return np.stack([joints[..., [0, 2]] @ forward[[0, 2]], joints[..., 1]], axis=-1)


def write_filmstrip(reference: np.ndarray, simulated: np.ndarray, path: str | Path, *, panels: int = 8,
                    title: str = "", fps: float = FPS) -> Path:
    """Write a PNG strip of ``panels`` moments of two (T, 22, 3) Y-up motions; returns the path."""
    reference, simulated = np.asarray(reference, float), np.asarray(simulated, float)
    _, forward = canonical_axes(reference)
    ref2, sim2 = _side_view(reference, forward), _side_view(simulated, forward)
    frames = np.linspace(0, len(reference) - 1, min(panels, len(reference))).round().astype(int)
    both = np.concatenate([ref2, sim2])
    height = max(both[..., 1].max(), 1.0) + 0.1
    fig, axes = plt.subplots(1, len(frames), figsize=(1.6 * len(frames), 3.2), sharey=True, squeeze=False)
    for ax, t in zip(axes[0], frames):
        centre = ref2[t, 0, 0]
        for pose, colour, width in ((ref2[t], "0.6", 3.0), (sim2[t], "tab:blue", 1.6)):
            for chain in KINEMATIC_CHAINS:
                ax.plot(pose[list(chain), 0], pose[list(chain), 1], color=colour, lw=width, solid_capstyle="round")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlim(centre - 0.9, centre + 0.9)
        ax.set_ylim(-0.05, height)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_title(f"{t / fps:.2f} s", fontsize=8)
    axes[0, 0].set_ylabel("height (m)")
    fig.suptitle(title or "reference (grey) vs simulated (blue)", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
