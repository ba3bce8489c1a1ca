"""The canonical 22-joint skeleton ("dsposer22"): the one definition every module refers to.

Joint order and parents follow SMPL's first 22 joints (the body without hands), with snake-case
names, so an SMPL/AMASS joint index maps to the same canonical index. Rigs with fewer spine joints
(e.g. Bandai-Namco: no third spine joint) fill the missing joint through their mapping file
(config/skeletons/*.yaml, ``derived:`` entries).

Hand index 0 is the left hand, 1 the right hand, everywhere in the package.
"""

from __future__ import annotations

from typing import Final

import numpy as np

SKELETON_NAME: Final = "dsposer22"

JOINT_NAMES: Final[tuple[str, ...]] = (
    "pelvis",  # 0
    "left_hip",  # 1
    "right_hip",  # 2
    "spine",  # 3  (SMPL spine1)
    "left_knee",  # 4
    "right_knee",  # 5
    "chest",  # 6  (SMPL spine2)
    "left_ankle",  # 7
    "right_ankle",  # 8
    "upper_chest",  # 9  (SMPL spine3)
    "left_foot",  # 10 (ball of the foot / toe base)
    "right_foot",  # 11
    "neck",  # 12
    "left_collar",  # 13
    "right_collar",  # 14
    "head",  # 15
    "left_shoulder",  # 16
    "right_shoulder",  # 17
    "left_elbow",  # 18
    "right_elbow",  # 19
    "left_wrist",  # 20
    "right_wrist",  # 21
)

# Parent of each joint (-1 for the root); a parent always precedes its children.
PARENTS: Final[tuple[int, ...]] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
)  # fmt: skip

NUM_JOINTS: Final = len(JOINT_NAMES)
JOINT_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(JOINT_NAMES)}

PELVIS: Final = JOINT_INDEX["pelvis"]
HEAD: Final = JOINT_INDEX["head"]
LEFT_WRIST: Final = JOINT_INDEX["left_wrist"]
RIGHT_WRIST: Final = JOINT_INDEX["right_wrist"]
# Wrist joint of hand index 0 (left) and 1 (right).
WRISTS: Final[tuple[int, int]] = (LEFT_WRIST, RIGHT_WRIST)
HAND_NAMES: Final[tuple[str, str]] = ("left", "right")

LEFT_HIP: Final = JOINT_INDEX["left_hip"]
RIGHT_HIP: Final = JOINT_INDEX["right_hip"]
LEFT_SHOULDER: Final = JOINT_INDEX["left_shoulder"]
RIGHT_SHOULDER: Final = JOINT_INDEX["right_shoulder"]

# Joint groups used by the metrics (AGRoL convention: upper = pelvis-up chain and arms).
LOWER_BODY: Final[tuple[int, ...]] = (1, 2, 4, 5, 7, 8, 10, 11)
UPPER_BODY: Final[tuple[int, ...]] = tuple(
    i for i in range(NUM_JOINTS) if i not in LOWER_BODY and i != PELVIS
)


def parents_array() -> np.ndarray:
    """Parents as an int64 array of shape (22,)."""
    return np.asarray(PARENTS, dtype=np.int64)


def joint_index(name: str) -> int:
    """Index of a canonical joint name; KeyError names the valid joints."""
    try:
        return JOINT_INDEX[name]
    except KeyError:
        valid = ", ".join(JOINT_NAMES)
        raise KeyError(f"unknown canonical joint {name!r}; valid: {valid}") from None


def children(joint: int) -> tuple[int, ...]:
    """Direct children of a joint."""
    return tuple(i for i, p in enumerate(PARENTS) if p == joint)


def mirror_index(joint: int) -> int:
    """Index of the left/right mirror joint (itself for the centre line)."""
    name = JOINT_NAMES[joint]
    if name.startswith("left_"):
        return JOINT_INDEX["right_" + name[5:]]
    if name.startswith("right_"):
        return JOINT_INDEX["left_" + name[6:]]
    return joint
