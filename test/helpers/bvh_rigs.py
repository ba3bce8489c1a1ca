"""Synthetic BVH takes of rigs other than Bandai's, for tests: a CMU-style 31-joint rig (120 fps
in the wild) and a LAFAN-style 22-joint rig (30 fps), both standing in a T-pose at rest, y up, the
actor facing +z with +x on its left; only the root has position channels, the joints rotate in
``Zrotation Yrotation Xrotation`` order.

The walk is a function of time (along +z at 1.2 m/s, legs and arms swinging at 1 Hz), so the same
motion can be written at any frame rate and in any length unit (``unit_m`` metres per file unit).
The rigs' offsets are made up here (plausible adult proportions), not taken from any dataset.
"""

from __future__ import annotations

import numpy as np

from dsposer_ros.geometry import axis_rotation, matrix_to_euler

Joint = tuple[str, str | None, tuple[float, float, float]]  # name, parent, offset in metres

CMU_RIG: tuple[Joint, ...] = (
    ("Hips", None, (0, 0, 0)),
    ("LHipJoint", "Hips", (0, 0, 0)),
    ("LeftUpLeg", "LHipJoint", (0.09, -0.07, 0)),
    ("LeftLeg", "LeftUpLeg", (0, -0.42, 0)),
    ("LeftFoot", "LeftLeg", (0, -0.40, 0)),
    ("LeftToeBase", "LeftFoot", (0, -0.06, 0.12)),
    ("RHipJoint", "Hips", (0, 0, 0)),
    ("RightUpLeg", "RHipJoint", (-0.09, -0.07, 0)),
    ("RightLeg", "RightUpLeg", (0, -0.42, 0)),
    ("RightFoot", "RightLeg", (0, -0.40, 0)),
    ("RightToeBase", "RightFoot", (0, -0.06, 0.12)),
    ("LowerBack", "Hips", (0, 0, 0)),
    ("Spine", "LowerBack", (0, 0.11, 0)),
    ("Spine1", "Spine", (0, 0.12, 0)),
    ("Neck", "Spine1", (0, 0.20, 0)),
    ("Neck1", "Neck", (0, 0.05, 0)),
    ("Head", "Neck1", (0, 0.05, 0)),
    ("LeftShoulder", "Spine1", (0.03, 0.17, 0)),
    ("LeftArm", "LeftShoulder", (0.14, 0, 0)),
    ("LeftForeArm", "LeftArm", (0.28, 0, 0)),
    ("LeftHand", "LeftForeArm", (0.25, 0, 0)),
    ("LeftFingerBase", "LeftHand", (0.04, 0, 0)),
    ("LeftHandIndex1", "LeftFingerBase", (0.03, 0, 0)),
    ("LThumb", "LeftHand", (0.02, 0, 0.03)),
    ("RightShoulder", "Spine1", (-0.03, 0.17, 0)),
    ("RightArm", "RightShoulder", (-0.14, 0, 0)),
    ("RightForeArm", "RightArm", (-0.28, 0, 0)),
    ("RightHand", "RightForeArm", (-0.25, 0, 0)),
    ("RightFingerBase", "RightHand", (-0.04, 0, 0)),
    ("RightHandIndex1", "RightFingerBase", (-0.03, 0, 0)),
    ("RThumb", "RightHand", (-0.02, 0, 0.03)),
)

LAFAN_RIG: tuple[Joint, ...] = (
    ("Hips", None, (0, 0, 0)),
    ("LeftUpLeg", "Hips", (0.09, -0.07, 0)),
    ("LeftLeg", "LeftUpLeg", (0, -0.42, 0)),
    ("LeftFoot", "LeftLeg", (0, -0.40, 0)),
    ("LeftToe", "LeftFoot", (0, -0.06, 0.12)),
    ("RightUpLeg", "Hips", (-0.09, -0.07, 0)),
    ("RightLeg", "RightUpLeg", (0, -0.42, 0)),
    ("RightFoot", "RightLeg", (0, -0.40, 0)),
    ("RightToe", "RightFoot", (0, -0.06, 0.12)),
    ("Spine", "Hips", (0, 0.10, 0)),
    ("Spine1", "Spine", (0, 0.12, 0)),
    ("Spine2", "Spine1", (0, 0.12, 0)),
    ("Neck", "Spine2", (0, 0.10, 0)),
    ("Head", "Neck", (0, 0.09, 0)),
    ("LeftShoulder", "Spine2", (0.03, 0.08, 0)),
    ("LeftArm", "LeftShoulder", (0.13, 0, 0)),
    ("LeftForeArm", "LeftArm", (0.27, 0, 0)),
    ("LeftHand", "LeftForeArm", (0.24, 0, 0)),
    ("RightShoulder", "Spine2", (-0.03, 0.08, 0)),
    ("RightArm", "RightShoulder", (-0.13, 0, 0)),
    ("RightForeArm", "RightArm", (-0.27, 0, 0)),
    ("RightHand", "RightForeArm", (-0.24, 0, 0)),
)

ROOT_CHANNELS = "Xposition Yposition Zposition Zrotation Yrotation Xrotation"
JOINT_CHANNELS = "Zrotation Yrotation Xrotation"
HIPS_HEIGHT_M = 0.95
SPEED_M_S = 1.2


def walk_pose(rig: tuple[Joint, ...], t: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Root position (T, 3) m and local rotations {joint: (T, 3, 3)} of the walk at times t (s)."""
    phase = 2 * np.pi * t  # one stride per second
    root = np.stack([np.zeros_like(t), HIPS_HEIGHT_M + 0.02 * np.sin(2 * phase), SPEED_M_S * t], -1)
    deg = np.deg2rad
    names = {n for n, _, _ in rig}
    rot = {
        "Hips": axis_rotation("y", deg(5) * np.sin(phase / 2)),
        "LeftUpLeg": axis_rotation("x", deg(25) * np.sin(phase)),
        "RightUpLeg": axis_rotation("x", -deg(25) * np.sin(phase)),
        "LeftLeg": axis_rotation("x", deg(15) * (1 + np.sin(phase + 1.0))),
        "RightLeg": axis_rotation("x", deg(15) * (1 - np.sin(phase + 1.0))),
        # T-pose arms hang down, swinging against the legs
        "LeftArm": axis_rotation("x", -deg(15) * np.sin(phase)) @ axis_rotation("z", deg(-75)),
        "RightArm": axis_rotation("x", deg(15) * np.sin(phase)) @ axis_rotation("z", deg(75)),
        "LeftForeArm": axis_rotation("z", np.full_like(t, deg(-10))),
        "RightForeArm": axis_rotation("z", np.full_like(t, deg(10))),
        "Head": axis_rotation("x", deg(8) + deg(3) * np.sin(phase)),
    }
    return root, {k: v for k, v in rot.items() if k in names}


def walk_bvh(rig: tuple[Joint, ...], fps: float, seconds: float, unit_m: float = 0.01) -> str:
    """BVH text of ``seconds`` of the walk at ``fps`` (frame i at i / fps), lengths in unit_m."""
    frames = round(seconds * fps)
    t = np.arange(frames) / fps
    root, rots = walk_pose(rig, t)
    lines = ["HIERARCHY"]
    children: dict[str | None, list[int]] = {}
    for i, (_, parent, _) in enumerate(rig):
        children.setdefault(parent, []).append(i)
    columns: list[np.ndarray] = []

    def emit(i: int, depth: int) -> None:
        name, parent, off = rig[i]
        pad = "  " * depth
        o = np.asarray(off) / unit_m
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
        r = rots.get(name, np.broadcast_to(np.eye(3), (frames, 3, 3)))
        euler = matrix_to_euler(r, "ZYX", degrees=True)
        if parent is None:
            lines.append(f"{pad}  CHANNELS 6 {ROOT_CHANNELS}")
            columns.append(root / unit_m)
        else:
            lines.append(f"{pad}  CHANNELS 3 {JOINT_CHANNELS}")
        columns.append(euler)
        kids = children.get(name, [])
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            end = 0.5 * o
            lines.extend([f"{pad}  End Site", f"{pad}  {{"])
            lines.extend([f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}", f"{pad}  }}"])
        lines.append(pad + "}")

    emit(0, 0)
    values = np.concatenate(columns, axis=1) if frames else np.zeros((0, 0))
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {1 / fps:.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"
