"""Ego-Exo4D readers: ego-pose body / hand annotations, camera poses, Aria trajectories.

Formats (annotations/ego_pose/{split}/...):
  body/{annotation|automatic}/{take_uid}.json: {frame: [{"annotation3D": {joint: {x, y, z}}, ...}]}
    with the 17 COCO joints (names like "left-wrist"; read as snake case).
  hand/{annotation|automatic}/{take_uid}.json: same layout, 21 joints per hand ("right_wrist",
    "left_index_3", ...).
  camera_pose/{take_uid}.json: {camera: {"camera_intrinsics": 3x3, "camera_extrinsics":
    {frame: 3x4 world -> camera}}}.
  takes/<take>/trajectory/closed_loop_trajectory.csv: Aria MPS device poses (~1 kHz).
Positions are metres in the take's world frame, which is gravity-aligned with z up (MPS); with a
trajectory, the world is levelled with its gravity column so that gravity is exactly -z.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from dsposer_ros.errors import DataError

COCO17: Final[tuple[str, ...]] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)  # fmt: skip
BODY_SKELETON: Final = "coco17"
# HandObservation keypoint order: wrist, thumb 1-4, index 1-4, middle 1-4, ring 1-4, little 1-4.
FINGERS: Final = ("thumb", "index", "middle", "ring", "pinky")
HAND21: Final[tuple[str, ...]] = ("wrist", *(f"{f}_{i}" for f in FINGERS for i in range(1, 5)))
# Optical camera frame (x right, y down, z forward) -> headset frame (x forward, y left, z up):
# R_hmd = R_camera @ OPTICAL_TO_HMD.
OPTICAL_TO_HMD: Final = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
TRAJECTORY_COLUMNS: Final = (
    "tracking_timestamp_us", "tx_world_device", "ty_world_device", "tz_world_device",
    "qx_world_device", "qy_world_device", "qz_world_device", "qw_world_device",
)  # fmt: skip


def _load_json(path: str | Path) -> Any:
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise DataError(f"{path}: cannot read JSON: {err}") from err


def _frame_keys(data: dict[str, Any], path: Path) -> list[int]:
    try:
        return sorted(int(k) for k in data)
    except ValueError as err:
        raise DataError(f"{path}: frame keys must be integers: {err}") from err


def _points(entry: Any, names: tuple[str, ...], prefix: str, path: Path, frame: int) -> np.ndarray:
    """(len(names), 3) from an annotation3D dict; NaN where a joint is absent."""
    out = np.full((len(names), 3), np.nan)
    if isinstance(entry, list):
        entry = entry[0] if entry else {}
    ann = entry.get("annotation3D", {}) if isinstance(entry, dict) else {}
    norm = {str(k).replace("-", "_"): v for k, v in ann.items()}
    for i, n in enumerate(names):
        v = norm.get(prefix + n)
        if v is None:
            continue
        try:
            out[i] = [float(v["x"]), float(v["y"]), float(v["z"])]
        except (KeyError, TypeError, ValueError) as err:
            raise DataError(
                f"{path}: frame {frame}, joint {prefix + n}: bad 3D point {v!r}"
            ) from err
    return out


@dataclass(frozen=True)
class Annotations:
    """Per-frame 3D points keyed by frame index; NaN where absent."""

    frames: np.ndarray  # (F,) int
    points: np.ndarray  # body: (F, 17, 3); hands: (F, 2, 21, 3)


def load_body(path: str | Path) -> Annotations:
    path = Path(path)
    data = _load_json(path)
    if not isinstance(data, dict):
        raise DataError(f"{path}: body annotation must map frame -> annotations")
    frames = _frame_keys(data, path)
    pts = (
        np.stack([_points(data[str(f)], COCO17, "", path, f) for f in frames])
        if frames
        else (np.zeros((0, 17, 3)))
    )
    return Annotations(np.asarray(frames, dtype=np.int64), pts)


def load_hands(path: str | Path) -> Annotations:
    path = Path(path)
    data = _load_json(path)
    if not isinstance(data, dict):
        raise DataError(f"{path}: hand annotation must map frame -> annotations")
    frames = _frame_keys(data, path)
    pts = np.zeros((len(frames), 2, 21, 3))
    for i, f in enumerate(frames):
        for h, side in enumerate(("left_", "right_")):
            pts[i, h] = _points(data[str(f)], HAND21, side, path, f)
    return Annotations(np.asarray(frames, dtype=np.int64), pts)


@dataclass(frozen=True)
class CameraPoses:
    name: str
    k: np.ndarray  # (3, 3)
    frames: np.ndarray  # (F,)
    world_to_camera: np.ndarray  # (F, 3, 4)

    def camera_to_world(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera centres (F, 3) and rotations camera -> world (F, 3, 3) (optical frame)."""
        r = self.world_to_camera[:, :, :3]
        t = self.world_to_camera[:, :, 3]
        rt = np.swapaxes(r, -1, -2)
        return -np.einsum("fab,fb->fa", rt, t), rt


def load_camera_poses(path: str | Path, camera: str | None = None) -> CameraPoses:
    """One camera's intrinsics and per-frame extrinsics (default: the first 'aria*' camera)."""
    path = Path(path)
    data = _load_json(path)
    cams = [k for k, v in data.items() if isinstance(v, dict) and "camera_extrinsics" in v]
    if camera is None:
        aria = [c for c in cams if c.lower().startswith("aria")]
        if not aria:
            raise DataError(f"{path}: no aria camera among {cams}")
        camera = aria[0]
    if camera not in cams:
        raise DataError(f"{path}: no camera {camera!r} (has {cams})")
    entry = data[camera]
    try:
        k = np.asarray(entry["camera_intrinsics"], dtype=np.float64).reshape(3, 3)
        ext = entry["camera_extrinsics"]
        frames = _frame_keys(ext, path)
        mats = np.asarray([ext[str(f)] for f in frames], dtype=np.float64).reshape(-1, 3, 4)
    except (KeyError, TypeError, ValueError) as err:
        raise DataError(f"{path}: camera {camera}: bad intrinsics/extrinsics: {err}") from err
    if not np.isfinite(mats).all() or not np.isfinite(k).all():
        raise DataError(f"{path}: camera {camera}: non-finite intrinsics or extrinsics")
    return CameraPoses(camera, k, np.asarray(frames, dtype=np.int64), mats)


@dataclass(frozen=True)
class Trajectory:
    """Aria closed-loop trajectory. Arrays (N, ...), world frame as in the file."""

    t_us: np.ndarray  # (N,) tracking_timestamp_us
    position: np.ndarray  # (N, 3)
    quat: np.ndarray  # (N, 4) xyzw world <- device
    velocity_device: np.ndarray | None  # (N, 3) m/s in the device frame
    angular_velocity_device: np.ndarray | None  # (N, 3) rad/s
    gravity_world: np.ndarray | None  # (N, 3) m/s^2


def load_trajectory(path: str | Path) -> Trajectory:
    path = Path(path)
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            cols = reader.fieldnames or []
            missing = [c for c in TRAJECTORY_COLUMNS if c not in cols]
            if missing:
                raise DataError(f"{path}: trajectory lacks columns {missing}")
            rows = list(reader)
    except OSError as err:
        raise DataError(f"{path}: cannot read trajectory: {err}") from err
    if not rows:
        raise DataError(f"{path}: empty trajectory")

    def block(names: list[str]) -> np.ndarray | None:
        if not all(n in cols for n in names):
            return None
        try:
            return np.asarray([[float(r[n]) for n in names] for r in rows])
        except (TypeError, ValueError) as err:
            raise DataError(f"{path}: non-numeric value in {names}: {err}") from err

    main = block(list(TRAJECTORY_COLUMNS))
    if main is None:  # unreachable: the columns were checked above
        raise DataError(f"{path}: trajectory lacks pose columns")
    if not np.isfinite(main).all():
        raise DataError(
            f"{path}: non-finite pose values, first at row {np.argwhere(~np.isfinite(main))[0][0]}"
        )
    if np.any(np.diff(main[:, 0]) <= 0):
        raise DataError(f"{path}: tracking_timestamp_us is not increasing")
    xyz = ("x", "y", "z")
    return Trajectory(
        t_us=main[:, 0].astype(np.int64),
        position=main[:, 1:4],
        quat=main[:, 4:8],
        velocity_device=block([f"device_linear_velocity_{a}_device" for a in xyz]),
        angular_velocity_device=block([f"angular_velocity_{a}_device" for a in xyz]),
        gravity_world=block([f"gravity_{a}_world" for a in xyz]),
    )


def levelling_rotation(gravity_world: np.ndarray | None) -> np.ndarray:
    """Rotation L with L @ g_hat = -z (the smallest one); identity without gravity."""
    if gravity_world is None:
        return np.eye(3)
    g = np.mean(np.asarray(gravity_world, dtype=np.float64).reshape(-1, 3), axis=0)
    n = np.linalg.norm(g)
    if not n > 0:
        return np.eye(3)
    a, b = g / n, np.array([0.0, 0.0, -1.0])
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:
        return np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)
