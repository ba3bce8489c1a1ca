"""AMASS take (.npz) + user-supplied SMPL/SMPL+H model -> bag with the standard topics.

The headset alignment is estimated from the take (signals.tracking.estimate_hmd_alignment); the
IMU is synthesised from the headset trajectory (AMASS has no IMU). The take (60 or 120 fps, or any
other rate) is resampled to 30 fps unless ``keep_rate``.
"""

from __future__ import annotations

from pathlib import Path

from dsposer_ros.bags.converters.bvh import track_from_canonical
from dsposer_ros.bags.converters.common import synthesise_imu, write_motion_bag
from dsposer_ros.data.amass import amass_canonical, load_amass_take, load_body_model
from dsposer_ros.data.resample import TARGET_FPS
from dsposer_ros.signals.visibility import FovConfig


def convert_amass(
    amass_npz: str | Path,
    model_file: str | Path,
    output_bag: Path,
    *,
    fps: float = TARGET_FPS,
    keep_rate: bool = False,
    up_axis: str = "+z",
    forward_axis: str = "+x",
    fov: FovConfig | None = None,
    imu: bool = True,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Convert one AMASS take to a bag at ``fps`` (``keep_rate``: the take's own rate)."""
    take = load_amass_take(amass_npz)
    model = load_body_model(model_file)
    target = None if keep_rate else fps
    joints, rots, rate = amass_canonical(take, model, target, up_axis, forward_axis)
    track = track_from_canonical(joints, rots, rate)
    track.description = {"source": str(amass_npz), "gender": take.gender, "model": str(model_file),
                         "source_fps": f"{take.fps:g}"}  # fmt: skip
    imu_track = synthesise_imu(track) if imu else None
    return write_motion_bag(Path(output_bag), track, imu_track, None, fov, overwrite, progress)
