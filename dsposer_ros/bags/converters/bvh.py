"""BVH take (any rig with a mapping file) -> bag with the standard topics (see common.py).

The take is resampled to 30 fps (any source rate; data.resample: the local pose is interpolated
before the kinematics) unless ``keep_rate``, so /hmd/pose etc. are 30 Hz like the training windows.
A mapping whose unit_scale puts the standing head outside 1.0-2.2 m above the feet is refused
(data.mapping.check_standing_height).

The headset pose is the head joint's position and the head joint's rotation times the rig
alignment A (signals.tracking.estimate_hmd_alignment): estimated from the take itself unless given
(``convert_bandai_take`` passes the one the training windows use). The IMU is synthesised from the
headset trajectory (common.synthesise_imu): mocap has no IMU.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.bags.converters.common import MotionTrack, synthesise_imu, write_motion_bag
from dsposer_ros.data.bvh import read_bvh
from dsposer_ros.data.mapping import SkeletonMapping, canonical_from_bvh, load_mapping
from dsposer_ros.data.resample import TARGET_FPS
from dsposer_ros.errors import DataError
from dsposer_ros.geometry import matrix_to_quat, quat_to_matrix
from dsposer_ros.signals.tracking import estimate_hmd_alignment
from dsposer_ros.signals.visibility import FovConfig


def track_from_canonical(
    joints: np.ndarray,
    rotations: np.ndarray,
    fps: float,
    alignment: np.ndarray | None = None,
) -> MotionTrack:
    """Canonical joints (F, 22, 3) m + global rotations (F, 22, 3, 3) -> MotionTrack."""
    joints = np.asarray(joints, dtype=np.float64)
    rotations = np.asarray(rotations, dtype=np.float64)
    a = (
        estimate_hmd_alignment(rotations[:, skeleton.HEAD], joints)
        if alignment is None
        else alignment
    )
    wrists = list(skeleton.WRISTS)
    quats = matrix_to_quat(rotations)
    return MotionTrack(
        fps=fps,
        head_position=joints[:, skeleton.HEAD],
        head_quat=matrix_to_quat(rotations[:, skeleton.HEAD] @ a),
        wrist_position=joints[:, wrists],
        wrist_quat=quats[:, wrists],
        body_position=joints,
        body_quat=quats,
    )


def _clip(n: int, fps: float, start_s: float, duration_s: float | None, source: str) -> slice:
    first = round(start_s * fps)
    last = n if duration_s is None else min(n, first + round(duration_s * fps))
    if not 0 <= first < last:
        raise DataError(
            f"{source}: clip start {start_s} s / duration {duration_s} s is outside the take "
            f"({n} frames at {fps:g} fps)"
        )
    return slice(first, last)


def convert_bvh(
    bvh_file: str | Path,
    output_bag: Path,
    *,
    mapping: SkeletonMapping | str | Path = "bandai",
    alignment: np.ndarray | None = None,
    start_s: float = 0.0,
    duration_s: float | None = None,
    fps: float = TARGET_FPS,
    keep_rate: bool = False,
    check_units: bool = True,
    fov: FovConfig | None = None,
    imu: bool = True,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Convert one .bvh file (or a clip of it) to a bag at ``fps`` (``keep_rate``: the file's
    rate); returns the bag folder."""
    m = mapping if isinstance(mapping, SkeletonMapping) else load_mapping(mapping)
    motion = read_bvh(bvh_file)
    rate = motion.fps if keep_rate else fps
    joints, rots = canonical_from_bvh(motion, m, fps=rate, check_units=check_units)
    sl = _clip(len(joints), rate, start_s, duration_s, str(bvh_file))
    if alignment is None:
        alignment = estimate_hmd_alignment(rots[:, skeleton.HEAD], joints)
    track = track_from_canonical(joints[sl], rots[sl], rate, alignment)
    track.description = {"source": str(bvh_file), "source_fps": f"{motion.fps:g}"}
    imu_track = synthesise_imu(track) if imu else None
    return write_motion_bag(Path(output_bag), track, imu_track, None, fov, overwrite, progress)


def convert_bandai_take(
    take: str,
    output_bag: Path,
    *,
    start_s: float = 0.0,
    duration_s: float | None = None,
    fov: FovConfig | None = None,
    imu: bool = True,
    cache_dir: str | Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Convert a Bandai take by name (e.g. 'dataset-2_wave-both-hands_normal_001') from the data
    cache, with the training windows' headset alignment, so the bag matches load_takes()."""
    from dsposer_ros.data import windows

    c = windows.get_corpus(cache_dir)
    k = c.take_index(take)
    fps = float(c.fps[k])
    whole = c.take_slice(k)
    sl = _clip(whole.stop - whole.start, fps, start_s, duration_s, take)
    frames = slice(whole.start + sl.start, whole.start + sl.stop)
    track = track_from_canonical(
        c.joints[frames], quat_to_matrix(c.quats[frames]), fps, windows.hmd_alignment(cache_dir)
    )
    track.description = {
        "take": take,
        "start_frame": str(sl.start),
        "frames": str(sl.stop - sl.start),
    }
    imu_track = synthesise_imu(track) if imu else None
    return write_motion_bag(Path(output_bag), track, imu_track, None, fov, overwrite, progress)
