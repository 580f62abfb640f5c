"""BVH export (and the small reader ``exporters.verify`` checks it with).

The 22-joint hierarchy in depth-first order; the root has 6 channels (X/Y/Z position, then rotations), every
other joint 3. One rotation order for all joints, ``Zrotation Yrotation Xrotation``: a joint's local transform is
Translate(offset) x Rz x Ry x Rx (degrees), world = parent x local; the root's position channels are its world
position (its OFFSET is zero), as Blender, Maya and MotionBuilder read them. Bone offsets are the rig's rest
pose (``exporters.rig``): BVH bones cannot change length, so the file carries the rigid rig, not the exact
joints. Leaves get non-zero End Sites (Blender stretches zero-length bones). Metres by default; ``scale``
multiplies every length (100 for centimetres). Frame Time = 1/fps, values written with 6 decimals.
"""
from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from exporters.atomic import atomic_path, check_output_path
from exporters.motion_input import check_motion
from exporters.resample import resample_rig
from exporters.rig import LEAVES, Naming, Rig, build_rig, dfs_order
from simdiff import Motion
from simdiff.errors import ExportError, MocapFormatError
from simdiff.skeleton import NUM_JOINTS, PARENTS

ROTATION_ORDER = "ZYX"  # intrinsic, as listed on the CHANNELS line
DECIMALS = 6


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{v:.{DECIMALS}f}" for v in values)


def euler_degrees(rotations: np.ndarray) -> np.ndarray:
    """(T, J, 4) w-first quaternions -> (T, J, 3) intrinsic Z, Y, X angles in degrees, unwrapped over time."""
    frames, joints = rotations.shape[:2]
    angles = Rotation.from_quat(rotations.reshape(-1, 4), scalar_first=True).as_euler(ROTATION_ORDER, degrees=True)
    return np.unwrap(angles.reshape(frames, joints, 3), period=360.0, axis=0)


def bvh_text(rig: Rig, *, scale: float = 1.0) -> str:
    """The BVH file for ``rig`` as text."""
    order = dfs_order()
    out = io.StringIO()
    out.write("HIERARCHY\n")
    rot_channels = " ".join(f"{axis}rotation" for axis in ROTATION_ORDER)
    depth_of = {0: 0}
    open_stack: list[int] = []

    def close_until(depth: int) -> None:
        while len(open_stack) > depth:
            joint = open_stack.pop()
            indent = "  " * len(open_stack)
            if joint in LEAVES:
                out.write(f"{indent}  End Site\n{indent}  {{\n")
                out.write(f"{indent}    OFFSET {_fmt(rig.end_sites[joint] * scale)}\n{indent}  }}\n")
            out.write(f"{indent}}}\n")

    for joint in order:
        depth = 0 if joint == 0 else depth_of[PARENTS[joint]] + 1
        depth_of[joint] = depth
        close_until(depth)
        indent = "  " * depth
        if joint == 0:
            out.write(f"ROOT {rig.names[0]}\n{{\n  OFFSET {_fmt(np.zeros(3))}\n")
            out.write(f"  CHANNELS 6 Xposition Yposition Zposition {rot_channels}\n")
        else:
            out.write(f"{indent}JOINT {rig.names[joint]}\n{indent}{{\n")
            out.write(f"{indent}  OFFSET {_fmt(rig.offsets[joint] * scale)}\n")
            out.write(f"{indent}  CHANNELS 3 {rot_channels}\n")
        open_stack.append(joint)
    close_until(0)

    angles = euler_degrees(rig.rotations)[:, order]  # (T, 22, 3)
    out.write(f"MOTION\nFrames: {rig.num_frames}\nFrame Time: {1.0 / rig.fps:.{DECIMALS + 2}f}\n")
    for t in range(rig.num_frames):
        out.write(_fmt(np.concatenate([rig.root[t] * scale, angles[t].reshape(-1)])) + "\n")
    return out.getvalue()


def write(motion: Motion, path: str | Path, *, scale: float = 1.0, fps: float | None = None,
          names: Naming = "smpl") -> Path:
    """Write ``motion`` as BVH.

    Args:
        scale: multiplies every length (1 = metres, 100 = centimetres).
        fps: None for the motion's rate, or one of ``exporters.resample.EXPORT_FPS``.
        names: "smpl" (``simdiff.skeleton.JOINT_NAMES``) or "mixamo".
    """
    motion = check_motion(motion)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
        raise ExportError(f"scale: expected a positive finite number, got {scale!r}")
    path = check_output_path(path, (".bvh",))
    text = bvh_text(resample_rig(build_rig(motion, names=names), fps), scale=float(scale))
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="ascii")
    return path


def rigid_error(motion: Motion) -> float:
    """The largest distance (metres) between a joint of ``motion`` and the same joint of its BVH (the rigid rig),
    over every frame at the motion's own rate: 0 up to rounding for a rigid skeleton (mocap), more for a
    generated one whose bones change length from frame to frame."""
    rig = build_rig(check_motion(motion))
    return float(np.linalg.norm(rig.joints() - rig.positions, axis=-1).max())


# ---------------------------------------------------------------- reading (for verification)

@dataclasses.dataclass(frozen=True)
class BvhClip:
    """A parsed BVH: hierarchy in file order, channel values per frame, and world positions by FK."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray  # (J, 3)
    channels: tuple[tuple[str, ...], ...]
    values: np.ndarray  # (T, total channels)
    frame_time: float

    def joints(self) -> np.ndarray:
        """(T, J, 3) world joint positions: local = Translate(offset or position channels) x rotations in order."""
        frames = self.values.shape[0]
        world_r = np.zeros((frames, len(self.names), 3, 3))
        world_p = np.zeros((frames, len(self.names), 3))
        column = 0
        for j, chans in enumerate(self.channels):
            block = self.values[:, column:column + len(chans)]
            column += len(chans)
            translation = np.broadcast_to(self.offsets[j], (frames, 3)).copy()
            if any(c.endswith("position") for c in chans):
                translation = np.stack([block[:, chans.index(f"{a}position")] for a in "XYZ"], axis=-1)
            rot = [c[0] for c in chans if c.endswith("rotation")]
            angles = np.stack([block[:, chans.index(f"{a}rotation")] for a in rot], axis=-1)
            local = Rotation.from_euler("".join(rot), angles, degrees=True).as_matrix()
            p = self.parents[j]
            if p < 0:
                world_r[:, j], world_p[:, j] = local, translation
            else:
                world_r[:, j] = world_r[:, p] @ local
                world_p[:, j] = world_p[:, p] + np.einsum("tij,tj->ti", world_r[:, p], translation)
        return world_p


def read(path: str | Path) -> BvhClip:
    """Parse a BVH file (End Sites are skipped). Raises MocapFormatError on malformed files."""
    tokens = Path(path).read_text(encoding="ascii", errors="replace").split()
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []  # enclosing blocks: joint index, or -1 for an End Site
    pending = -1  # the block the next "{" opens
    i = 1 if tokens[:1] == ["HIERARCHY"] else 0
    try:
        while tokens[i] != "MOTION":
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                names.append(tokens[i + 1])
                parents.append(stack[-1] if stack else -1)
                pending = len(names) - 1
                i += 2
            elif tok == "End":
                pending = -1
                i += 2
            elif tok == "{":
                stack.append(pending)
                i += 1
            elif tok == "}":
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                if stack[-1] != -1:
                    offsets.append([float(v) for v in tokens[i + 1:i + 4]])
                i += 4
            elif tok == "CHANNELS":
                n = int(tokens[i + 1])
                channels.append(tuple(tokens[i + 2:i + 2 + n]))
                i += 2 + n
            else:
                raise ValueError(f"unexpected token {tok!r}")
        frames = int(tokens[tokens.index("Frames:", i) + 1])
        at = tokens.index("Time:", i) + 1
        frame_time = float(tokens[at])
        width = sum(len(c) for c in channels)
        values = np.array(tokens[at + 1:at + 1 + frames * width], dtype=np.float64).reshape(frames, width)
    except (IndexError, ValueError) as exc:
        raise MocapFormatError(f"{path}: not a readable BVH file ({exc})") from exc
    if not (len(names) == len(offsets) == len(channels)):
        raise MocapFormatError(f"{path}: {len(names)} joints but {len(offsets)} offsets and {len(channels)} channel lists")
    return BvhClip(tuple(names), tuple(parents), np.array(offsets), tuple(channels), values, frame_time)
