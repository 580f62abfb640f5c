"""Contact sheet: one strip of poses per library family, rendered headless (matplotlib Agg) to a PNG."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from simdiff.data.library.body import assemble
from simdiff.data.library.family import FAMILIES
from simdiff.skeleton import KINEMATIC_CHAINS

#: Families whose gesture reads best from the front, as a viewer facing the person sees it (their left on the
#: right of the picture); the rest are drawn from the body's left side (walking to the right).
FRONT_VIEW = {"jumping_jacks", "wave", "arm_circles", "sidestep", "stretch", "punch", "spin", "turn_in_place", "hop"}
POSES = 7
SPACING = 0.75  # metres between poses of a strip


def contact_sheet(out: str | Path, seed: int = 0, columns: int = 3) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted(FAMILIES)
    rows = int(np.ceil(len(names) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(5.2 * columns, 1.9 * rows))
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, POSES))
    for ax, name in zip(axes.flat, names):
        made = FAMILIES[name](np.random.default_rng([seed, 7]))
        joints = assemble(made.tracks)
        front = name in FRONT_VIEW
        h = 0 if front else 2  # horizontal axis: x (front view) or z (side view)
        frames = np.linspace(0, len(joints) - 1, POSES).round().astype(int)
        for i, f in enumerate(frames):
            pose = joints[f]
            shift = i * SPACING - pose[0, h]
            for chain in KINEMATIC_CHAINS:
                ax.plot(pose[chain, h] + shift, pose[chain, 1], "-", lw=1.4,
                        color=colors[i], solid_capstyle="round")
        ax.axhline(0.0, color="0.4", lw=0.6)
        ax.set_xlim(-0.6, SPACING * (POSES - 1) + 0.6)
        ax.set_ylim(-0.05, 2.25)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{name} ({'front' if front else 'side'}, {len(joints) / 20:.1f} s): {made.captions[0].text}",
                     fontsize=7.5)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
