"""Converters resample any source rate to 30 Hz bags: 120 fps CMU-style BVH, 25 fps BVH, 50 and
120 fps AMASS, 60 fps Ego-Exo4D annotations and the ~1 kHz Aria trajectory; --keep-rate keeps it."""

import csv
from pathlib import Path

import numpy as np
import pytest
from helpers.bvh_rigs import CMU_RIG, walk_bvh
from helpers.converter_inputs import read_bag, stamp_ns, write_egoexo, write_tiny_smpl

from dsposer_ros import skeleton as sk
from dsposer_ros.bags import messages as m
from dsposer_ros.bags.converters.amass import convert_amass
from dsposer_ros.bags.converters.bvh import convert_bvh
from dsposer_ros.bags.converters.cli import run_convert
from dsposer_ros.bags.converters.egoexo import convert_egoexo
from dsposer_ros.data.amass import amass_canonical, load_amass_take, load_body_model
from dsposer_ros.data.bvh import read_bvh
from dsposer_ros.data.egoexo import OPTICAL_TO_HMD, TRAJECTORY_COLUMNS
from dsposer_ros.data.mapping import canonical_from_bvh, load_mapping
from dsposer_ros.errors import DataError
from dsposer_ros.geometry import axis_rotation, matrix_to_quat, quat_to_matrix

CMU_UNIT_M = 0.0254 / 0.45


def poses(topics: dict[str, list]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (N,) ns, positions (N, 3), quaternions (N, 4) of /hmd/pose."""
    msgs = [msg for _, msg in topics["/hmd/pose"]]
    p = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for q in msgs])
    o = [q.pose.orientation for q in msgs]
    return (
        np.array([stamp_ns(q) for q in msgs]),
        p,
        np.array([[q.x, q.y, q.z, q.w] for q in o]),
    )


def grid_ns(n: int, fps: float = 30.0) -> np.ndarray:
    return m.BASE_STAMP_NS + np.round(np.arange(n) * 1e9 / fps).astype(np.int64)


def test_120_fps_bvh_gives_a_30_hz_bag(tmp_path: Path) -> None:
    bvh = tmp_path / "walk_120.bvh"
    bvh.write_text(walk_bvh(CMU_RIG, 120.0, 2.0, CMU_UNIT_M))
    bag = convert_bvh(bvh, tmp_path / "bag", mapping="cmu", progress=False)
    topics = read_bag(bag)
    assert {k: len(v) for k, v in topics.items()} == dict.fromkeys(topics, 60)
    stamps, head, _ = poses(topics)
    np.testing.assert_array_equal(stamps, grid_ns(60))  # the exact 30 fps grid
    assert len(stamps) / 30 == read_bvh(bvh).num_frames / 120  # same length in seconds
    imu = [stamp_ns(msg) for _, msg in topics["/hmd/imu"]]
    np.testing.assert_array_equal(imu, stamps)
    # the head at the grid times is the source's head at frames 0, 4, 8, ...
    source, _ = canonical_from_bvh(read_bvh(bvh), load_mapping("cmu"))
    np.testing.assert_allclose(head, source[::4, sk.HEAD], atol=1e-12)
    # --keep-rate: the file's 120 Hz
    run_convert("bvh", [str(bvh), "--mapping", "cmu", "--keep-rate", "--out", str(tmp_path / "k")])
    stamps120, head120, _ = poses(read_bag(tmp_path / "k"))
    np.testing.assert_array_equal(stamps120, grid_ns(240, 120.0))
    np.testing.assert_allclose(head120[::4], head, atol=1e-12)


def test_25_fps_bvh_is_interpolated_onto_the_grid(tmp_path: Path) -> None:
    for fps in (25.0, 30.0):
        (tmp_path / f"walk_{fps:g}.bvh").write_text(walk_bvh(CMU_RIG, fps, 2.0, CMU_UNIT_M))
        convert_bvh(tmp_path / f"walk_{fps:g}.bvh", tmp_path / f"bag{fps:g}", mapping="cmu",
                    progress=False)  # fmt: skip
    stamps, head, quat = poses(read_bag(tmp_path / "bag25"))
    _, head30, quat30 = poses(read_bag(tmp_path / "bag30"))
    np.testing.assert_array_equal(stamps, grid_ns(59))  # 50 frames span 1.96 s
    err = np.linalg.norm(head - head30[:59], axis=-1)
    assert err.max() < 0.005  # linear interpolation between 40 ms samples
    turn = np.abs(np.sum(quat * quat30[:59], axis=-1))
    assert np.degrees(2 * np.arccos(np.clip(turn, 0, 1))).max() < 1.0


def test_bvh_in_the_wrong_unit_is_refused(tmp_path: Path) -> None:
    bvh = tmp_path / "walk_cm.bvh"
    bvh.write_text(walk_bvh(CMU_RIG, 120.0, 1.0, unit_m=0.01))
    with pytest.raises(DataError, match=r"set unit_scale to 0\.01 \(centimetres\) in .*cmu\.yaml"):
        convert_bvh(bvh, tmp_path / "bag", mapping="cmu", progress=False)
    assert not (tmp_path / "bag").exists()
    run_convert(
        "bvh", [str(bvh), "--mapping", "cmu", "--no-unit-check", "--out", str(tmp_path / "b")]
    )
    assert len(read_bag(tmp_path / "b")["/hmd/pose"]) == 30


def write_amass_take(path: Path, fps: float, seconds: float) -> None:
    n = round(seconds * fps)
    t = np.arange(n) / fps
    poses = np.zeros((n, 72))
    poses[:, 2] = 0.8 * t  # turning about z at 0.8 rad/s
    poses[:, 3 * 18] = 0.5 * np.sin(2 * np.pi * t)  # left elbow
    trans = np.stack([1.1 * t, np.zeros(n), np.full(n, 1.0)], -1)
    np.savez(path, poses=poses, trans=trans, betas=np.zeros(10), gender="male",
             mocap_framerate=fps)  # fmt: skip


@pytest.mark.parametrize(("fps", "frames"), [(120.0, 60), (50.0, 60), (60.0, 60)])
def test_amass_any_rate_to_30_hz(tmp_path: Path, fps: float, frames: int) -> None:
    write_tiny_smpl(tmp_path / "model.npz")
    write_amass_take(tmp_path / "take.npz", fps, 2.0)
    bag = convert_amass(tmp_path / "take.npz", tmp_path / "model.npz", tmp_path / "bag",
                        progress=False)  # fmt: skip
    stamps, _, _ = poses(read_bag(bag))
    n_src = round(2.0 * fps)
    assert len(stamps) == len(range(int((n_src - 1) * 30 / fps + 1e-9) + 1))
    np.testing.assert_array_equal(stamps, grid_ns(len(stamps)))
    body = [msg for _, msg in read_bag(bag)["/ground_truth/body"]]
    pelvis = np.array([[b.poses[0].position.x for b in body]])[0]
    joints, _, _ = amass_canonical(
        load_amass_take(tmp_path / "take.npz"), load_body_model(tmp_path / "model.npz")
    )
    # the root moves linearly: exact at any rate; at an integer ratio every joint is exact
    np.testing.assert_allclose(pelvis - pelvis[0], 1.1 * np.arange(len(stamps)) / 30, atol=1e-9)
    if fps in (120.0, 60.0):
        step = round(fps / 30)
        got = np.array(
            [[[p.position.x, p.position.y, p.position.z] for p in b.poses] for b in body]
        )
        np.testing.assert_allclose(got, joints[::step][: len(got)], atol=1e-12)


def write_moving_trajectory(path: Path, seconds: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """An Aria trajectory at ~1 kHz (jittered stamps): moving along x at 0.8 m/s, turning about the
    world z at 1.5 rad/s. Returns the sample times (s) and positions."""
    rng = np.random.default_rng(3)
    t = np.arange(round(seconds * 1000)) * 1e-3 + rng.uniform(-2e-4, 2e-4, round(seconds * 1000))
    t[0] = 0.0
    base = OPTICAL_TO_HMD.T  # device (optical) axes so that the headset looks along +x at yaw 0
    rot = axis_rotation("z", 1.5 * t) @ base
    pos = np.stack([0.5 + 0.8 * t, np.full_like(t, 2.0), np.full_like(t, 1.6)], -1)
    q = matrix_to_quat(rot)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRAJECTORY_COLUMNS)
        for i in range(len(t)):
            w.writerow([round(1_000_000 + t[i] * 1e6), *pos[i], *q[i]])
    return t, pos


def test_aria_trajectory_at_1_khz_gives_30_hz_head_poses(tmp_path: Path) -> None:
    write_moving_trajectory(tmp_path / "traj.csv")
    bag = convert_egoexo(tmp_path / "bag", trajectory_csv=tmp_path / "traj.csv", progress=False)
    stamps, head, quat = poses(read_bag(bag))
    np.testing.assert_array_equal(stamps, grid_ns(15))  # 0 .. 0.4999 s
    tk = np.arange(15) / 30
    # positions linear and a constant-rate turn: interpolation is exact up to the us stamps
    np.testing.assert_allclose(head[:, 0], 0.5 + 0.8 * tk, atol=1e-6)
    np.testing.assert_allclose(quat_to_matrix(quat), axis_rotation("z", 1.5 * tk), atol=1e-5)
    # the trajectory's first row at video time 0.1 s: the bag's head starts at frame 3
    bag = convert_egoexo(tmp_path / "late", trajectory_csv=tmp_path / "traj.csv",
                         trajectory_offset_s=0.1, progress=False)  # fmt: skip
    stamps, head, _ = poses(read_bag(bag))
    assert stamps[0] == grid_ns(4)[3] and len(stamps) == 15  # frames 3 .. 17
    np.testing.assert_allclose(head[0, 0], 0.5, atol=1e-6)


def test_egoexo_60_fps_annotations_to_30_hz(tmp_path: Path) -> None:
    p = write_egoexo(tmp_path, frames=12)  # camera still; hands on even 60 fps frames
    kw = {"camera_pose_json": p["cam"], "body_json": p["body"], "hand_json": p["hand"],
          "video_fps": 60.0, "progress": False}  # fmt: skip
    topics = read_bag(convert_egoexo(tmp_path / "bag", **kw))
    stamps, head, _ = poses(topics)
    np.testing.assert_array_equal(stamps, grid_ns(6))  # 60 fps frames 0, 2, .., 10
    np.testing.assert_allclose(head, np.tile([1.0, 2.0, 1.5], (6, 1)), atol=1e-12)
    gt = [msg for _, msg in topics["/ground_truth/hands"]]
    assert [len(g.right.keypoints) for g in gt] == [21] * 6  # every 30 Hz frame is an even one
    bodies = [msg for _, msg in topics["/ground_truth/body"]]
    assert all(len(b.joint_names) == 17 for b in bodies)  # 60 fps frame 1 (no nose) is skipped
    keep = read_bag(convert_egoexo(tmp_path / "keep", keep_rate=True, **kw))
    stamps60, _, _ = poses(keep)
    np.testing.assert_array_equal(stamps60, grid_ns(12, 60.0))
    gt60 = [msg for _, msg in keep["/ground_truth/hands"]]
    assert [len(g.right.keypoints) for g in gt60[:2]] == [21, 0]
    assert "nose" not in [msg for _, msg in keep["/ground_truth/body"]][1].joint_names
