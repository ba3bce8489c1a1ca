"""Small synthetic BVH takes in the Bandai-Namco layout (y up, cm, actors face +z, every joint
with 6 channels Xposition Yposition Zposition Zrotation Xrotation Yrotation), for tests and
examples. The rest pose stands upright: spine along +y, arms along +-x (+x = the actor's left),
legs along -y. The motion walks along +z and raises the right arm forward.
"""

from __future__ import annotations

import numpy as np

# name, parent name, offset (cm)
RIG: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("joint_Root", None, (0, 0, 0)),
    ("Hips", "joint_Root", (0, 95, 0)),
    ("Spine", "Hips", (0, 12, 0)),
    ("Chest", "Spine", (0, 12, 0)),
    ("Neck", "Chest", (0, 24, 0)),
    ("Head", "Neck", (0, 8, 0)),
    ("Shoulder_L", "Chest", (4, 20, 0)),
    ("UpperArm_L", "Shoulder_L", (14, 0, 0)),
    ("LowerArm_L", "UpperArm_L", (28, 0, 0)),
    ("Hand_L", "LowerArm_L", (25, 0, 0)),
    ("Shoulder_R", "Chest", (-4, 20, 0)),
    ("UpperArm_R", "Shoulder_R", (-14, 0, 0)),
    ("LowerArm_R", "UpperArm_R", (-28, 0, 0)),
    ("Hand_R", "LowerArm_R", (-25, 0, 0)),
    ("UpperLeg_L", "Hips", (9, -5, 0)),
    ("LowerLeg_L", "UpperLeg_L", (0, -42, 0)),
    ("Foot_L", "LowerLeg_L", (0, -40, 0)),
    ("Toes_L", "Foot_L", (0, -7, 12)),
    ("UpperLeg_R", "Hips", (-9, -5, 0)),
    ("LowerLeg_R", "UpperLeg_R", (0, -42, 0)),
    ("Foot_R", "LowerLeg_R", (0, -40, 0)),
    ("Toes_R", "Foot_R", (0, -7, 12)),
)
CHANNELS = "Xposition Yposition Zposition Zrotation Xrotation Yrotation"


def synthetic_motion(
    frames: int = 60, speed_cm: float = 4.0, raise_right_deg: float = 100.0, seed: int = 0
) -> np.ndarray:
    """(frames, 22 * 6) channel values: walk along +z, right arm raised forward over the take."""
    rng = np.random.default_rng(seed)
    values = np.zeros((frames, len(RIG), 6))
    for j, (_, _, off) in enumerate(RIG):
        values[:, j, :3] = off
    t = np.arange(frames)
    values[:, 1, 2] = speed_cm * t  # Hips z
    values[:, 1, 1] = 95 + 1.5 * np.sin(t / 3)  # bob
    values[:, 1, 5] = 5 * np.sin(t / 10)  # Hips yaw (Yrotation, degrees)
    values[:, 5, 4] = 8.0  # Head pitched down a little (Xrotation)
    r_up = [n for n, _, _ in RIG].index("UpperArm_R")
    l_up = [n for n, _, _ in RIG].index("UpperArm_L")
    # Arms hang down: rotate about z (right: +80 deg brings -x towards -y; left: -80).
    values[:, r_up, 3] = 80.0
    values[:, l_up, 3] = -80.0
    # Raise the right arm forward: rotation about the arm's own axis then pitch (Yrotation).
    values[:, r_up, 5] = np.linspace(0, raise_right_deg, frames)
    values[:, 1:, 3:] += rng.normal(scale=0.3, size=(frames, len(RIG) - 1, 3))  # not the root
    return values.reshape(frames, -1)


def bvh_text(motion: np.ndarray, frame_time: float = 1 / 30, frames: int | None = None) -> str:
    """BVH text for the synthetic rig; ``frames`` overrides the header's Frames count."""
    children: dict[str | None, list[int]] = {}
    for i, (_, parent, _) in enumerate(RIG):
        children.setdefault(parent, []).append(i)
    lines = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        name, parent, off = RIG[i]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {off[0]} {off[1]} {off[2]}")
        lines.append(f"{pad}  CHANNELS 6 {CHANNELS}")
        kids = children.get(name, [])
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 0 0", f"{pad}  }}"])
        lines.append(pad + "}")

    emit(0, 0)
    lines += ["MOTION", f"Frames:\t{motion.shape[0] if frames is None else frames}"]
    lines.append(f"Frame Time:\t{frame_time:.7f}")
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    return "\n".join(lines) + "\n"
