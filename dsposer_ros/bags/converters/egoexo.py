"""Ego-Exo4D take (ego-pose annotations, camera poses, Aria trajectory) -> bag.

Frames lie on the exact 30 fps grid (``fps``; frame k at k / fps s on the video clock, where video
frame i is at i / ``video_fps``), stamps BASE_STAMP_NS + k / fps; ``keep_rate`` keeps the video's
frames instead. Every source is read at the frame times through data.resample (positions
linearly, rotations by slerp): the video-rate camera poses and annotations (exact lookups when the
rates agree; an interpolated point is known only where both neighbours are annotated) and the
~1 kHz Aria trajectory. Frames without a head pose (gaps in the camera poses) are left out.
  /hmd/pose: the Aria RGB camera's pose turned into the headset frame (x forward, y left, z up:
    R_hmd = R_camera @ OPTICAL_TO_HMD); without camera poses, the trajectory's device pose at the
    frame times with the same turn (an approximation: the Aria device frame is not the RGB
    camera's), frames from video time 0 on.
  /hmd/imu: from the trajectory where given (angular velocity from the file, linear acceleration
    from the derivative of the world velocity minus gravity), in the headset frame, every
    ``imu_step``-th row (~100 Hz: an IMU keeps its own rate); the trajectory's first row is at
    video time ``trajectory_offset_s`` (default 0).
  /camera/camera_info: the camera's intrinsics (image size from the caller: not in the files).
  /ground_truth/hands, /hands/device: wrist position from the hand annotation (else the body's
    wrist), no orientation, 21 keypoints when all are annotated; absent hands are not visible.
  /ground_truth/body: the annotated COCO-17 joints (skeleton "coco17"), absent ones left out.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsposer_ros.bags.converters.common import (
    CameraTrack,
    ImuTrack,
    MotionTrack,
    write_motion_bag,
)
from dsposer_ros.bags.messages import BASE_STAMP_NS, frame_stamp_ns
from dsposer_ros.data import egoexo as ee
from dsposer_ros.data import resample
from dsposer_ros.errors import DataError
from dsposer_ros.geometry import matrix_to_quat, quat_to_matrix
from dsposer_ros.signals.visibility import FovConfig


def _dense(frames: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values (F, ...) at sorted integer frame numbers -> every frame number from the first to the
    last, and the values with NaN rows on the frames that have none."""
    first = int(frames[0])
    dense = np.full((int(frames[-1]) - first + 1, *values.shape[1:]), np.nan)
    dense[np.asarray(frames, dtype=np.int64) - first] = values
    return np.arange(first, first + len(dense)), dense


def _at_times(
    frames: np.ndarray, values: np.ndarray, video_fps: float, t_s: np.ndarray
) -> np.ndarray:
    """Frame-indexed annotations (F, ...) read at times t_s (M,): (M, ...), NaN where unknown."""
    if len(frames) == 0:
        return np.full((len(t_s), *values.shape[1:]), np.nan)
    f, dense = _dense(frames, values)
    return resample.resample_at(f / video_fps, t_s).linear(dense)


def _imu_from_trajectory(
    traj: ee.Trajectory, level: np.ndarray, step: int, offset_ns: int
) -> ImuTrack | None:
    if traj.angular_velocity_device is None or traj.velocity_device is None:
        return None
    r_dev = level @ quat_to_matrix(traj.quat)  # device -> levelled world
    r_hmd = r_dev @ ee.OPTICAL_TO_HMD
    t_s = (traj.t_us - traj.t_us[0]) * 1e-6
    v_world = np.einsum("nab,nb->na", r_dev, traj.velocity_device)
    acc = np.stack([np.gradient(v_world[:, i], t_s) for i in range(3)], -1)
    g = np.array([0.0, 0.0, -9.80665])
    if traj.gravity_world is not None:
        g = (level @ traj.gravity_world.T).T
    specific = acc - g
    sel = slice(None, None, max(1, step))
    omega_hmd = traj.angular_velocity_device @ ee.OPTICAL_TO_HMD  # row-wise M^T w
    f_hmd = np.einsum("nba,nb->na", r_hmd, specific)
    stamps = BASE_STAMP_NS + offset_ns + (traj.t_us - traj.t_us[0]) * 1000
    return ImuTrack(
        stamps[sel].astype(np.int64), omega_hmd[sel], f_hmd[sel], matrix_to_quat(r_hmd[sel])
    )


def convert_egoexo(
    output_bag: Path,
    *,
    camera_pose_json: str | Path | None = None,
    body_json: str | Path | None = None,
    hand_json: str | Path | None = None,
    trajectory_csv: str | Path | None = None,
    camera: str | None = None,
    image_size: tuple[int, int] = (1408, 1408),
    video_fps: float = 30.0,
    fps: float = resample.TARGET_FPS,
    keep_rate: bool = False,
    imu_step: int = 10,
    trajectory_offset_s: float = 0.0,
    fov: FovConfig | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Convert one Ego-Exo4D take; needs camera_pose_json or trajectory_csv for the head.

    ``video_fps``: the rate of the frame numbers in the annotations and camera poses; ``fps``: the
    bag's rate (``keep_rate``: video_fps).
    """
    if camera_pose_json is None and trajectory_csv is None:
        raise DataError("Ego-Exo4D conversion needs a camera_pose JSON or a trajectory CSV")
    traj = ee.load_trajectory(trajectory_csv) if trajectory_csv is not None else None
    level = ee.levelling_rotation(None if traj is None else traj.gravity_world)
    cam = ee.load_camera_poses(camera_pose_json, camera) if camera_pose_json is not None else None
    body = ee.load_body(body_json) if body_json is not None else None
    hands = ee.load_hands(hand_json) if hand_json is not None else None
    offset_ns = round(trajectory_offset_s * 1e9)
    rate = video_fps if keep_rate else fps

    if cam is not None and len(cam.frames):
        centre, r_cam = cam.camera_to_world()
        f, centre_d = _dense(cam.frames, centre)
        _, quat_d = _dense(cam.frames, matrix_to_quat(r_cam))
        frames, r = resample.to_grid(f / video_fps, rate)
        head_pos, head_q = r.linear(centre_d), r.slerp(quat_d)
    elif traj is not None:
        t_s = (traj.t_us - traj.t_us[0]) * 1e-6 + trajectory_offset_s
        frames, r = resample.to_grid(t_s, rate)
        head_pos, head_q = r.linear(traj.position), r.slerp(traj.quat)
        keep = frames >= 0  # the bag starts at video time 0
        frames, head_pos, head_q = frames[keep], head_pos[keep], head_q[keep]
    else:
        frames = np.zeros(0, dtype=np.int64)
    if len(frames):
        known = np.isfinite(head_pos).all(-1) & np.isfinite(head_q).all(-1)
        frames, head_pos, head_q = frames[known], head_pos[known] @ level.T, head_q[known]
    if len(frames) == 0:
        raise DataError("Ego-Exo4D take has no frame with a head pose")
    head_rot = level @ quat_to_matrix(head_q) @ ee.OPTICAL_TO_HMD
    n = len(frames)
    t_out = frames / rate

    wrist = np.full((n, 2, 3), np.nan)
    keypoints = None
    body_pos, body_valid = None, None
    if body is not None:
        body_pos = _at_times(body.frames, body.points, video_fps, t_out) @ level.T
        body_valid = np.isfinite(body_pos).all(-1)
        wrist[:, 0] = body_pos[:, ee.COCO17.index("left_wrist")]
        wrist[:, 1] = body_pos[:, ee.COCO17.index("right_wrist")]
    if hands is not None:
        keypoints = _at_times(hands.frames, hands.points, video_fps, t_out) @ level.T
        has = np.isfinite(keypoints[:, :, 0]).all(-1)
        wrist[has] = keypoints[:, :, 0][has]
    valid = np.isfinite(wrist).all(-1)
    track = MotionTrack(
        fps=rate,
        head_position=head_pos,
        head_quat=matrix_to_quat(head_rot),
        wrist_position=np.nan_to_num(wrist),
        wrist_quat=None,
        wrist_valid=valid,
        hand_keypoints=keypoints,
        body_position=None if body_pos is None else np.nan_to_num(body_pos),
        body_valid=body_valid,
        body_joint_names=ee.COCO17,
        body_skeleton=ee.BODY_SKELETON,
        stamps_ns=frame_stamp_ns(frames, rate),
    )
    imu = _imu_from_trajectory(traj, level, imu_step, offset_ns) if traj is not None else None
    camera_track = None
    if cam is not None:
        camera_track = CameraTrack(cam.k, int(image_size[0]), int(image_size[1]))
    return write_motion_bag(Path(output_bag), track, imu, camera_track, fov, overwrite, progress)
