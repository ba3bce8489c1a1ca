"""Floor height and the wearer's forward from the first seconds of standing (numpy only).

Tracking spaces differ: OpenXR's STAGE / SteamVR's standing universe put the floor at height 0,
a LOCAL space puts the origin at the headset's start pose (head height ~0). The models read the
head's height above the floor (a crouch looks like one), so a stream whose head stands outside a
plausible height is lifted: floor = median head height - the wearer's standing head height.
The forward direction is the mean heading over the same seconds; turning the world so the wearer
starts facing +x is optional (the models do not depend on the heading, displays do).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from dsposer_ros.geometry import matrix_to_quat, quat_to_matrix, yaw_matrix

PLAUSIBLE_HEAD_HEIGHT_M: Final = (1.0, 2.2)  # a standing adult's eyes above the floor
STANDING_SPEED_M_S: Final = 0.25  # the calibration seconds should be (nearly) still


@dataclass(frozen=True)
class HeadsetCalibration:
    """World correction p' = Rz(-yaw) (p - [x0, y0, floor])."""

    floor_z_m: float = 0.0
    forward_yaw_rad: float = 0.0
    origin_xy_m: tuple[float, float] = (0.0, 0.0)
    standing: bool = True  # the head kept still during the calibration seconds
    floor_source: str = "tracking space"  # or "wearer height": how the floor was found
    head_height_m: float = float("nan")

    def apply(
        self, position: np.ndarray, quat_xyzw: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        turn = yaw_matrix(np.array(-self.forward_yaw_rad))
        offset = np.array([*self.origin_xy_m, self.floor_z_m])
        pos = (np.asarray(position, dtype=np.float64) - offset) @ turn.T
        if quat_xyzw is None:
            return pos, None
        return pos, matrix_to_quat(turn @ quat_to_matrix(np.asarray(quat_xyzw, np.float64)))

    def describe(self) -> str:
        still = "standing still" if self.standing else "MOVING (calibrate standing still)"
        return (
            f"floor at z = {self.floor_z_m:+.3f} m ({self.floor_source}), head "
            f"{self.head_height_m:.2f} m above it, facing {np.degrees(self.forward_yaw_rad):+.0f}"
            f" deg, {still}"
        )


def head_yaw(quat_xyzw: np.ndarray) -> np.ndarray:
    """Heading (rad) of the head's forward (x) axis, REP 103."""
    forward = quat_to_matrix(np.asarray(quat_xyzw, np.float64))[..., :, 0]
    return np.arctan2(forward[..., 1], forward[..., 0])


def calibrate(
    stamps_s: np.ndarray,
    positions: np.ndarray,
    quats_xyzw: np.ndarray,
    wearer_head_height_m: float = 1.6,
    align_forward: bool = False,
) -> HeadsetCalibration:
    """Calibration from REP 103 head poses (N, 3), (N, 4) at stamps (N,) seconds."""
    positions = np.asarray(positions, np.float64)
    z = float(np.median(positions[:, 2]))
    lo, hi = PLAUSIBLE_HEAD_HEIGHT_M
    if lo <= z <= hi:
        floor, source = 0.0, "tracking space"
    else:
        floor, source = z - wearer_head_height_m, "wearer height"
    yaw = head_yaw(quats_xyzw)
    forward = float(np.arctan2(np.sin(yaw).mean(), np.cos(yaw).mean()))
    duration = float(stamps_s[-1] - stamps_s[0]) if len(stamps_s) > 1 else 0.0
    path = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())
    standing = duration <= 0 or path / duration <= STANDING_SPEED_M_S
    return HeadsetCalibration(
        floor_z_m=floor,
        forward_yaw_rad=forward if align_forward else 0.0,
        origin_xy_m=(float(positions[0, 0]), float(positions[0, 1])) if align_forward else (0, 0),
        standing=bool(standing),
        floor_source=source,
        head_height_m=z - floor,
    )
