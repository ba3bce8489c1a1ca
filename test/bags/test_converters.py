"""Converters to bags (BVH, AMASS, Ego-Exo4D) and the message builders, by write-then-read."""

import json
from pathlib import Path

import numpy as np
import pytest
from helpers.converter_inputs import read_bag, stamp_ns, write_egoexo, write_tiny_smpl

from dsposer_ros import skeleton as sk
from dsposer_ros.bags import messages as m
from dsposer_ros.bags.converters import common
from dsposer_ros.bags.converters.amass import convert_amass
from dsposer_ros.bags.converters.bvh import convert_bvh
from dsposer_ros.bags.converters.egoexo import convert_egoexo
from dsposer_ros.bags.io import deserialize, get_typestore, serialize
from dsposer_ros.data.amass import amass_canonical, load_amass_take, load_body_model
from dsposer_ros.data.synthetic import bvh_text, synthetic_motion
from dsposer_ros.errors import BagError, DataError
from dsposer_ros.geometry import axis_rotation, matrix_to_quat, quat_to_matrix
from dsposer_ros.signals.visibility import hands_visible


def test_source_constants_match_the_message_definition() -> None:
    cls = get_typestore().types["dsposer_msgs/msg/HandObservation"]
    assert cls.SOURCE_GROUND_TRUTH == m.SOURCE_GROUND_TRUTH
    assert cls.SOURCE_SIMULATED_FOV == m.SOURCE_SIMULATED_FOV
    assert cls.SOURCE_DEVICE_TRACKING == m.SOURCE_DEVICE_TRACKING


def test_message_builders_round_trip() -> None:
    t = m.BASE_STAMP_NS + 123
    q = matrix_to_quat(axis_rotation("z", 0.3))
    msgs = [
        m.pose_stamped(t, "world", np.array([1.0, 2, 3]), q),
        m.tf_message([m.transform_stamped(t, "world", "head", np.ones(3), q)]),
        m.hand_observations(
            t,
            "world",
            m.hand_observation(
                True, m.SOURCE_GROUND_TRUTH, np.ones(3), q, keypoints=np.zeros((21, 3))
            ),
            m.hand_observation(False, m.SOURCE_SIMULATED_FOV, np.ones(3), q),
        ),
        m.body_pose(t, "world", np.zeros((22, 3)), np.tile(q, (22, 1))),
        m.imu(t, "head", np.zeros(3), np.array([0, 0, 9.8])),
        m.camera_info(t, "camera", np.eye(3), 640, 480),
    ]
    for msg in msgs:
        back = deserialize(serialize(msg, msg.__msgtype__), msg.__msgtype__)
        assert type(back).__name__ == type(msg).__name__
    back = deserialize(serialize(msgs[2], msgs[2].__msgtype__), msgs[2].__msgtype__)
    assert back.left.visible and len(back.left.keypoints) == 21 and back.left.has_orientation
    assert not back.right.visible and back.right.wrist_pose.position.x == 0.0
    assert back.header.stamp.sec == 1_700_000_000 and back.header.stamp.nanosec == 123
    assert msgs[4].orientation_covariance[0] == -1.0
    np.testing.assert_allclose(msgs[5].p, [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0])
    with pytest.raises(ValueError):
        m.body_pose(t, "world", np.zeros((21, 3)))


def test_bvh_take_to_bag(tmp_path: Path) -> None:
    bvh = tmp_path / "dataset-2_raise-up-right-hand_normal_001.bvh"
    bvh.write_text(bvh_text(synthetic_motion(frames=45, raise_right_deg=170)))
    bag = convert_bvh(bvh, tmp_path / "bag", progress=False)
    topics = read_bag(bag)
    assert set(topics) == {
        "/hmd/pose",
        "/tf",
        "/hmd/imu",
        "/ground_truth/hands",
        "/hands/device",
        "/ground_truth/body",
    }
    assert all(len(v) == 45 for v in topics.values())
    poses = [msg for _, msg in topics["/hmd/pose"]]
    stamps = np.array([stamp_ns(p) for p in poses])
    assert stamps[0] == m.BASE_STAMP_NS
    np.testing.assert_allclose(np.diff(stamps), 1e9 / 30, atol=1)
    assert [t for t, _ in topics["/hmd/pose"]] == stamps.tolist()
    head = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in poses])
    quat = np.array(
        [
            [p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w]
            for p in poses
        ]
    )
    assert poses[0].header.frame_id == "world"
    tf = topics["/tf"][0][1].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("world", "head")
    # headset x axis faces the walking direction (+x) and is level
    fwd = quat_to_matrix(quat)[:, :, 0]
    assert np.all(fwd[:, 0] > 0.9)
    body = topics["/ground_truth/body"][0][1]
    assert body.skeleton == "dsposer22" and list(body.joint_names) == list(sk.JOINT_NAMES)
    np.testing.assert_allclose(body.poses[sk.HEAD].position.z, head[0, 2])
    gt = [msg for _, msg in topics["/ground_truth/hands"]]
    dev = [msg for _, msg in topics["/hands/device"]]
    assert all(g.left.visible and g.right.visible for g in gt)
    assert all(g.left.source == m.SOURCE_GROUND_TRUTH and g.left.has_orientation for g in gt)
    wrists = np.array(
        [
            [
                [h.wrist_pose.position.x, h.wrist_pose.position.y, h.wrist_pose.position.z]
                for h in (g.left, g.right)
            ]
            for g in gt
        ]
    )
    expect = hands_visible(head, quat_to_matrix(quat), wrists)
    got = np.array([[d.left.visible, d.right.visible] for d in dev])
    np.testing.assert_array_equal(got, expect)
    assert got[:, 1].any() and not got[:5, 1].any()  # the raised right hand enters the view
    assert all(d.left.source == m.SOURCE_SIMULATED_FOV for d in dev)


def test_synthesised_imu_at_rest_and_turning() -> None:
    f, fps = 10, 30.0
    yaw = 0.05 * np.arange(f)  # rad per frame
    track = common.MotionTrack(
        fps=fps,
        head_position=np.tile([0.0, 0, 1.6], (f, 1)),
        head_quat=matrix_to_quat(axis_rotation("z", yaw)),
        wrist_position=np.zeros((f, 2, 3)),
    )
    imu = common.synthesise_imu(track)
    np.testing.assert_allclose(imu.angular_velocity, np.tile([0, 0, 0.05 * fps], (f, 1)), atol=1e-9)
    np.testing.assert_allclose(imu.linear_acceleration, np.tile([0, 0, 9.80665], (f, 1)), atol=1e-9)


def test_amass_forward_kinematics_known_answer(tmp_path: Path) -> None:
    rest = write_tiny_smpl(tmp_path / "model.npz")
    poses = np.zeros((4, 156))
    poses[1, 2] = np.pi / 2  # frame 1: root turned 90 deg about z
    poses[2, 3 * 18 + 0] = 0.5  # frame 2: left elbow bent
    trans = np.tile([1.0, 2.0, 0.0], (4, 1))
    np.savez(
        tmp_path / "take.npz",
        poses=poses,
        trans=trans,
        betas=np.array([1.0, 0, 0, 0]),
        gender="female",
        mocap_framerate=120.0,
    )
    take = load_amass_take(tmp_path / "take.npz")
    joints, rots, fps = amass_canonical(take, load_body_model(tmp_path / "model.npz"))
    assert fps == 120.0 and joints.shape == (4, 22, 3)
    shaped = rest[:22] + np.array([0, 0, 0.1])  # beta 0 = 1 lifts every vertex by 0.1
    np.testing.assert_allclose(joints[0], shaped + trans[0], atol=1e-12)
    rz = axis_rotation("z", np.pi / 2)
    np.testing.assert_allclose(
        joints[1], (shaped - shaped[0]) @ rz.T + shaped[0] + trans[0], atol=1e-12
    )
    np.testing.assert_allclose(rots[1, sk.HEAD], rz, atol=1e-12)
    wrist, elbow = sk.LEFT_WRIST, sk.JOINT_INDEX["left_elbow"]
    bent = axis_rotation("x", 0.5) @ (shaped[wrist] - shaped[elbow]) + shaped[elbow] + trans[0]
    np.testing.assert_allclose(joints[2, wrist], bent, atol=1e-12)
    np.testing.assert_allclose(joints[2, elbow], joints[0, elbow], atol=1e-12)
    _, _, fps30 = amass_canonical(take, load_body_model(tmp_path / "model.npz"), target_fps=30)
    assert fps30 == 30.0


def test_amass_take_to_bag(tmp_path: Path) -> None:
    write_tiny_smpl(tmp_path / "model.npz")
    n = 24
    poses = np.zeros((n, 72))
    poses[:, 2] = np.linspace(0, 1, n)
    trans = np.stack([np.linspace(0, 1, n), np.zeros(n), np.full(n, 1.0)], -1)
    np.savez(
        tmp_path / "take.npz",
        poses=poses,
        trans=trans,
        betas=np.zeros(10),
        gender="male",
        mocap_framerate=60.0,
    )
    bag = convert_amass(
        tmp_path / "take.npz",
        tmp_path / "model.npz",
        tmp_path / "bag",
        fps=30,
        progress=False,
    )
    topics = read_bag(bag)
    assert len(topics["/hmd/pose"]) == n // 2 and len(topics["/ground_truth/body"]) == n // 2
    assert "/camera/camera_info" not in topics
    with pytest.raises(BagError, match="exists already"):
        convert_amass(tmp_path / "take.npz", tmp_path / "model.npz", bag, progress=False)


def test_amass_bad_input(tmp_path: Path) -> None:
    np.savez(tmp_path / "model.npz", v_template=np.zeros((3, 3)))
    with pytest.raises(DataError, match=r"model\.npz: body model lacks"):
        load_body_model(tmp_path / "model.npz")
    np.savez(tmp_path / "take.npz", poses=np.zeros((2, 72)), trans=np.zeros((2, 3)))
    with pytest.raises(
        DataError, match=r"take\.npz: AMASS take lacks \['betas', 'mocap_framerate'\]"
    ):
        load_amass_take(tmp_path / "take.npz")
    poses = np.zeros((2, 72))
    poses[1, 5] = np.nan
    np.savez(
        tmp_path / "nan.npz",
        poses=poses,
        trans=np.zeros((2, 3)),
        betas=np.zeros(10),
        mocap_framerate=30.0,
    )
    with pytest.raises(DataError, match="non-finite values in poses, first at frame 1"):
        load_amass_take(tmp_path / "nan.npz")


def test_egoexo_take_to_bag(tmp_path: Path) -> None:
    p = write_egoexo(tmp_path)
    bag = convert_egoexo(
        tmp_path / "bag",
        camera_pose_json=p["cam"],
        body_json=p["body"],
        hand_json=p["hand"],
        trajectory_csv=p["traj"],
        image_size=(400, 400),
        imu_step=10,
        progress=False,
    )
    topics = read_bag(bag)
    assert len(topics["/hmd/pose"]) == 6 and len(topics["/camera/camera_info"]) == 6
    pose = topics["/hmd/pose"][0][1].pose
    np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z], [1, 2, 1.5])
    q = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
    np.testing.assert_allclose(quat_to_matrix(np.array(q)), np.eye(3), atol=1e-9)  # x forward
    info = topics["/camera/camera_info"][0][1]
    assert (info.width, info.height) == (400, 400) and info.k[0] == 150.0
    gt = [msg for _, msg in topics["/ground_truth/hands"]]
    dev = [msg for _, msg in topics["/hands/device"]]
    # hands annotated on even frames (wrist from the hand annotation, 21 keypoints); odd frames
    # fall back to the body's wrist (x = 1.10, no keypoints); never an orientation
    assert all(g.right.visible and not g.right.has_orientation for g in gt)
    assert [g.right.wrist_pose.position.x for g in gt[:2]] == pytest.approx([1.5, 1.10])
    assert [len(g.right.keypoints) for g in gt[:2]] == [21, 0]
    # right hand straight ahead is in the 90 deg cone, the left 31 deg to the left too; the body's
    # wrists (0.5 m below the eyes, 0.1 m ahead) are not
    assert dev[0].right.visible and dev[0].left.visible and not dev[1].right.visible
    # body: COCO-17, the nose missing on frame 1
    bodies = [msg for _, msg in topics["/ground_truth/body"]]
    assert bodies[0].skeleton == "coco17" and len(bodies[0].joint_names) == 17
    assert "nose" not in bodies[1].joint_names and len(bodies[1].joint_names) == 16
    # IMU from the trajectory: 25 samples, at rest: +g along the headset's up axis
    imus = [msg for _, msg in topics["/hmd/imu"]]
    assert len(imus) == 25
    acc = imus[3].linear_acceleration
    np.testing.assert_allclose([acc.x, acc.y, acc.z], [0, 0, 9.81], atol=1e-6)
    w = imus[3].angular_velocity  # 0.2 rad/s about optical +y (down) = headset -z
    np.testing.assert_allclose([w.x, w.y, w.z], [0, 0, -0.2], atol=1e-9)
    times = [t for topic in topics.values() for t, _ in topic]
    assert min(times) == m.BASE_STAMP_NS


def test_egoexo_trajectory_only_and_bad_input(tmp_path: Path) -> None:
    p = write_egoexo(tmp_path)
    bag = convert_egoexo(tmp_path / "bag", trajectory_csv=p["traj"], progress=False)
    topics = read_bag(bag)
    assert len(topics["/hmd/pose"]) == 8  # frames at 0 .. 0.249 s, 30 fps
    assert "/ground_truth/body" not in topics
    with pytest.raises(DataError, match="needs a camera_pose JSON or a trajectory CSV"):
        convert_egoexo(tmp_path / "x", body_json=p["body"])
    bad = tmp_path / "bad.csv"
    bad.write_text("graph_uid,tracking_timestamp_us\ng,1\n")
    with pytest.raises(DataError, match=r"bad\.csv: trajectory lacks columns"):
        convert_egoexo(tmp_path / "y", trajectory_csv=bad)
    (tmp_path / "frames.json").write_text(json.dumps({"first": []}))
    with pytest.raises(DataError, match="frame keys must be integers"):
        convert_egoexo(
            tmp_path / "z", camera_pose_json=p["cam"], body_json=tmp_path / "frames.json"
        )
    with pytest.raises(DataError, match="no camera 'aria09'"):
        convert_egoexo(tmp_path / "w", camera_pose_json=p["cam"], camera="aria09")


def test_bundled_bags_chain_test_takes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import io
    import tarfile

    from dsposer_ros.bags.converters import make_bundled
    from dsposer_ros.data import windows

    test_take, train_take = "dataset-2_wave-both-hands_normal_030", "dataset-2_walk_normal_001"
    data = tmp_path / "data"
    data.mkdir()
    with tarfile.open(data / "bandai-motion-9.tar.xz", "w:xz", preset=0) as tar:
        for k, name in enumerate((test_take, "dataset-2_walk_normal_009", train_take)):
            blob = bvh_text(synthetic_motion(frames=30 + k, seed=k)).encode()
            info = tarfile.TarInfo(f"Bandai-Namco-Research-Motiondataset-2/data/{name}.bvh")
            info.size = len(blob)
            tar.addfile(info, io.BytesIO(blob))
    monkeypatch.setenv("DSPOSER_BANDAI_DIR", str(data))
    windows._CORPUS.clear()
    cache = tmp_path / "cache"
    assert windows.split_of(test_take) == "test"
    track, imu, listing = make_bundled.chain_takes((test_take, test_take), cache)
    assert [(t, n) for t, _, n in listing] == [(test_take, 30), (test_take, 30)]
    assert listing[1][1] == pytest.approx(29 / 30 + make_bundled.GAP_S)
    assert track.num_frames == 60 and len(imu.stamps_ns) == 60
    np.testing.assert_allclose(track.body_position[[0, 30], sk.PELVIS, :2], 0.0, atol=1e-6)
    assert np.all(np.diff(track.stamps()) > 0)
    with pytest.raises(DataError, match="train split, not test"):
        make_bundled.chain_takes((train_take,), cache)
    monkeypatch.setattr(make_bundled, "BUNDLES", {"b": (test_take,)})
    made = make_bundled.make_bundled(tmp_path / "bags", cache)
    assert len(read_bag(tmp_path / "bags" / "b")["/hmd/pose"]) == 30 and "b" in made
    windows._CORPUS.clear()


def test_body_model_from_pickle(tmp_path: Path) -> None:
    import pickle

    write_tiny_smpl(tmp_path / "model.npz")
    with np.load(tmp_path / "model.npz") as z:
        raw = {k: z[k] for k in z.files}
    with (tmp_path / "model.pkl").open("wb") as f:
        pickle.dump(raw, f)
    a, b = load_body_model(tmp_path / "model.pkl"), load_body_model(tmp_path / "model.npz")
    np.testing.assert_array_equal(a.parents, b.parents)
    assert a.parents[0] == -1 and a.num_joints == 24
