"""AMASS take (.npz) + user-supplied SMPL/SMPL+H model -> bag with the standard topics.

The headset alignment is estimated from the take (signals.tracking.estimate_hmd_alignment); the
IMU is synthesised from the headset trajectory (AMASS has no IMU).
"""

from __future__ import annotations

from pathlib import Path

from dsposer_ros.bags.converters.bvh import track_from_canonical
from dsposer_ros.bags.converters.common import synthesise_imu, write_motion_bag
from dsposer_ros.data.amass import amass_canonical, load_amass_take, load_body_model
from dsposer_ros.signals.visibility import FovConfig


def convert_amass(
    amass_npz: str | Path,
    model_file: str | Path,
    output_bag: Path,
    *,
    target_fps: float | None = 30.0,
    up_axis: str = "+z",
    forward_axis: str = "+x",
    fov: FovConfig | None = None,
    imu: bool = True,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Convert one AMASS take; ``target_fps`` subsamples by an integer step (None: keep)."""
    take = load_amass_take(amass_npz)
    model = load_body_model(model_file)
    joints, rots, fps = amass_canonical(take, model, target_fps, up_axis, forward_axis)
    track = track_from_canonical(joints, rots, fps)
    track.description = {"source": str(amass_npz), "gender": take.gender, "model": str(model_file)}
    imu_track = synthesise_imu(track) if imu else None
    return write_motion_bag(Path(output_bag), track, imu_track, None, fov, overwrite, progress)
