"""The egocentric bag converter: camera, hand placement, compositing, the bundled bag, and the
guided-search planner it is used to measure (detection/pipeline.GuidedSearch)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.bags.converters import egocentric as ego
from dsposer_ros.bags.converters import egocentric_render as render
from dsposer_ros.bags.io import BagReader
from dsposer_ros.detection.lift import CameraIntrinsics, project
from dsposer_ros.detection.pipeline import EgocentricHandPipeline, GuidedSearch, SearchPlan
from dsposer_ros.detection.visibility import ImageRoi
from dsposer_ros.errors import DetectionError
from dsposer_ros.geometry import quat_to_matrix

BAG = Path(__file__).resolve().parents[2] / "bags" / "bandai_test_egocentric"
HEAD_POS = np.array([0.0, 0.0, 1.5])
HEAD_QUAT = np.array([0.0, 0.0, 0.0, 1.0])


def ahead_of_camera(
    camera: render.EgocentricCamera, depth: float, u: float, v: float
) -> np.ndarray:
    """World point at pixel (u, v) and optical depth ``depth`` for the level head above."""
    t = camera.t_world_optical(HEAD_POS, HEAD_QUAT)
    ray = np.linalg.inv(camera.k) @ np.array([u, v, 1.0])
    return t[:3, :3] @ (ray * depth) + t[:3, 3]


def synthetic_sprite() -> render.HandSprite:
    alpha = np.zeros((48, 64), np.float32)
    alpha[10:38, 0:60] = 1.0
    bgr = np.full((48, 64, 3), 200, np.uint8)
    return render.HandSprite(bgr, alpha, np.array([0.0, 24.0]), np.array([1.0, 0.0]), 60.0)


def test_camera_looks_down_by_its_pitch_and_matches_its_intrinsics() -> None:
    cam = render.EgocentricCamera()
    forward = quat_to_matrix(cam.camera_in_head[3:]) @ np.array([1.0, 0.0, 0.0])
    assert np.allclose(forward, [np.cos(np.radians(35)), 0, -np.sin(np.radians(35))])
    assert np.allclose(cam.k, [[240, 0, 240], [0, 240, 180], [0, 0, 1]])
    t = cam.t_world_optical(HEAD_POS, HEAD_QUAT)
    assert np.allclose(t[:3, 2], forward)  # optical z = camera forward
    assert np.allclose(t[:3, 3], HEAD_POS + np.array([0.10, 0.0, 0.08]))


def test_hand_is_placed_at_the_projected_wrist_scaled_by_depth() -> None:
    cam, sprite = render.EgocentricCamera(), synthetic_sprite()
    t = cam.t_world_optical(HEAD_POS, HEAD_QUAT)
    wrist = ahead_of_camera(cam, 0.4, 300.0, 200.0)
    elbow = ahead_of_camera(cam, 0.4, 300.0, 300.0)  # forearm pointing up in the image
    p = render.place_hand(0, wrist, elbow, t, cam, sprite, 0.18)
    assert p is not None
    assert np.allclose(p.wrist_px, [300.0, 200.0])
    assert p.depth == pytest.approx(0.4)
    assert p.scale == pytest.approx(240 * 0.18 / 0.4 / 60.0)
    assert p.angle == pytest.approx(-np.pi / 2)  # fingers continue the forearm: up
    behind = t[:3, 3] - 0.3 * t[:3, 2]
    assert render.place_hand(0, behind, elbow, t, cam, sprite, 0.18) is None


def test_composite_reports_how_much_of_the_hand_is_in_the_image() -> None:
    cam, sprite = render.EgocentricCamera(), synthetic_sprite()
    image = np.zeros((cam.height, cam.width, 3), np.uint8)
    inside = render.Placement(0, np.array([200.0, 180.0]), 0.5, 0.0, 1.0, 0.0)
    assert render.composite(image, inside, sprite) == pytest.approx(1.0, abs=0.02)
    assert image[180, 230].tolist() == [200, 200, 200]  # pasted right of the wrist (fingers +x)
    assert image[180, 190].tolist() == [0, 0, 0]  # nothing behind the wrist
    half = render.Placement(0, np.array([cam.width - 30.0, 180.0]), 0.5, 0.0, 1.0, 0.0)
    assert 0.3 < render.composite(image.copy(), half, sprite) < 0.7
    gone = render.Placement(0, np.array([cam.width + 10.0, 180.0]), 0.5, 0.0, 1.0, 0.0)
    assert render.composite(image.copy(), gone, sprite) == 0.0


def test_background_has_floor_and_wall_and_no_skin() -> None:
    cam = render.EgocentricCamera()
    image = render.render_background(cam, cam.t_world_optical(HEAD_POS, HEAD_QUAT))
    assert image.shape == (cam.height, cam.width, 3) and image.dtype == np.uint8
    assert image[-1].std() > 5  # checkered floor at the bottom
    red_minus_blue = image[..., 2].astype(int) - image[..., 0].astype(int)
    assert red_minus_blue.max() <= 12  # nothing the hand cut-out rule would call skin


def test_hand_photo_cut_out_and_mirror(shared_dir: Path) -> None:
    photo = shared_dir / "data" / "hand-images" / "handSrc.jpg"
    sprite = render.hand_sprite(photo)
    share = sprite.alpha.mean()
    assert 0.25 < share < 0.6, share  # an open palm filling a good part of the close-up
    assert sprite.alpha[int(render.PHOTO_WRIST[1]), 20] > 0.9  # the wrist region is hand
    assert sprite.alpha[20, 600] < 0.1  # the table top-right is not
    m = sprite.mirrored()
    assert np.array_equal(m.alpha, sprite.alpha[:, ::-1])
    assert m.wrist[0] == pytest.approx(639 - render.PHOTO_WRIST[0])
    assert m.direction[0] < 0


def test_photo_keypoints_match_the_detector(shared_dir: Path) -> None:
    from dsposer_ros.detection.hand_detector import HandKeypointDetector
    from dsposer_ros.detection.model_files import LANDMARK_ONNX, PALM_ONNX, default_model_dir

    d = default_model_dir()
    if not ((d / PALM_ONNX).is_file() and (d / LANDMARK_ONNX).is_file()):
        if os.environ.get("DSPOSER_REQUIRE_HAND_MODEL", "") == "1":
            pytest.fail(f"hand model not installed in {d}")
        pytest.skip(f"hand model not installed in {d}")
    import cv2

    image = cv2.imread(str(shared_dir / "data" / "hand-images" / "handSrc.jpg"))
    hands = HandKeypointDetector.from_path(d).detect(image, "bgr8")
    assert len(hands) == 1 and hands[0].handedness == "left"
    kp = hands[0].keypoints_2d
    assert np.linalg.norm(kp[0] - render.PHOTO_WRIST) < 2.0
    assert np.linalg.norm(kp[9] - render.PHOTO_MIDDLE_MCP) < 2.0
    assert np.linalg.norm(kp[12] - render.PHOTO_MIDDLE_TIP) < 2.0
    k3 = hands[0].keypoints_3d
    assert np.linalg.norm(k3[12] - k3[0]) == pytest.approx(
        render.PHOTO_MODEL_HAND_LENGTH_M, abs=0.002
    )


def test_bundled_bag_is_small_and_consistent() -> None:
    if not BAG.is_dir():
        pytest.skip(f"{BAG} not made")
    size = sum(f.stat().st_size for f in BAG.iterdir())
    assert size < 6_000_000
    with BagReader(BAG) as r:
        topics = r.topics()
        assert {t: i.count for t, i in topics.items()} == {
            t: 221
            for t in (
                "/hmd/pose",
                "/tf",
                "/camera/camera_info",
                "/camera/image_raw/compressed",
                "/ground_truth/hands",
                "/ground_truth/hands_in_image",
                "/ground_truth/body",
            )
        }
        stamps: dict[str, list[int]] = {}
        logs: dict[str, list[int]] = {}
        info = None
        for bm, msg in r.decoded(
            ["/hmd/pose", "/camera/image_raw/compressed", "/camera/camera_info"]
        ):
            stamps.setdefault(bm.topic, []).append(
                msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            )
            logs.setdefault(bm.topic, []).append(bm.log_time_ns)
            if bm.topic == "/camera/camera_info":
                info = msg
    assert stamps["/hmd/pose"] == stamps["/camera/image_raw/compressed"]
    # each image is recorded after its frame's head pose and before the next one
    gap = np.array(logs["/camera/image_raw/compressed"]) - np.array(logs["/hmd/pose"])
    assert np.all(gap == render.IMAGE_LATENCY_NS)
    assert info is not None and np.allclose(np.reshape(info.k, (3, 3)), render.EgocentricCamera().k)
    s, share, _ = ego.read_hands_in_image(BAG)
    assert s.tolist() == stamps["/hmd/pose"]
    full = share >= 0.999
    assert full[:, 0].sum() >= 80 and full[:, 1].sum() >= 80 and (share == 0).all(1).sum() >= 10


def test_bundled_bag_hands_lie_where_the_ground_truth_projects() -> None:
    if not BAG.is_dir():
        pytest.skip(f"{BAG} not made")
    images, poses, k, size = ego._bag_frames(BAG)
    stamps, share, wrists = ego.read_hands_in_image(BAG)
    red = []
    for i in np.flatnonzero((share >= 0.999).any(axis=1))[::15]:
        side = int(np.argmax(share[i] >= 0.999))
        t = poses[int(stamps[i])]
        u, v = project((t[:3, :3].T @ (wrists[i, side] - t[:3, 3]))[None], k)[0]
        assert 0 <= u < size[0] and 0 <= v < size[1]
        patch = images[i][int(v) - 2 : int(v) + 3, int(u) + 2 : int(u) + 7].astype(int)
        red.append((patch[..., 2] - patch[..., 0]).mean())  # just past the wrist: skin
    assert np.median(red) > 12


def test_convert_a_few_frames(tmp_path: Path) -> None:
    from dsposer_ros.data import windows

    try:
        windows.get_corpus(None)
    except Exception as err:  # no Bandai archives / cache on this machine
        pytest.skip(f"Bandai corpus not available: {err}")
    out = ego.convert_egocentric("dataset-1_bow_sad_001", tmp_path / "bag", max_frames=5)
    assert out["frames"] == 5
    with BagReader(tmp_path / "bag") as r:
        assert r.topics()["/camera/image_raw/compressed"].count == 5
    with pytest.raises(Exception, match="split"):
        ego.convert_egocentric("dataset-2_walk_normal_001", tmp_path / "train", max_frames=1)


def test_guided_search_plans_regions_and_out_of_view() -> None:
    cam = render.EgocentricCamera()
    intr = CameraIntrinsics(cam.k)
    t = cam.t_world_optical(HEAD_POS, HEAD_QUAT)
    seen = ahead_of_camera(cam, 0.5, 240.0, 180.0)
    hidden = HEAD_POS + np.array([0.0, 0.3, -0.6])  # hanging at the side, below the view
    guide = GuidedSearch(n_sigma=3.0, max_age_s=0.5, hand_speed=1.0, search_regions=True)
    assert guide.plan(0, intr, t, (480, 360)).predicted == (False, False)
    mean = np.stack([seen, hidden])[None]
    guide.update(np.array([1_000_000_000]), mean, np.full((1, 2, 3), 0.02**2))
    plan = guide.plan(1_000_000_000, intr, t, (480, 360))
    assert plan.regions[0] is not None and plan.regions[1] is None and not plan.all_out_of_view
    x0, y0 = plan.regions[0].x0, plan.regions[0].y0
    assert x0 < 240 < plan.regions[0].x1 and y0 < 180 < plan.regions[0].y1
    guide.update(
        np.array([1_000_000_000]), np.stack([hidden, hidden])[None], np.full((1, 2, 3), 0.02**2)
    )
    assert guide.plan(1_000_000_000, intr, t, (480, 360)).all_out_of_view
    # an old prediction grows with the hand speed until it may reach the image again
    assert not guide.plan(1_400_000_000, intr, t, (480, 360)).all_out_of_view
    assert guide.plan(2_000_000_000, intr, t, (480, 360)).predicted == (False, False)  # too old
    with pytest.raises(DetectionError):
        guide.update(np.array([1, 2]), mean, np.zeros((1, 2, 3)))
    with pytest.raises(DetectionError):
        guide.update(np.array([1]), mean, -np.ones((1, 2, 3)))


class CountingDetector:
    """Stands in for HandKeypointDetector: finds nothing, records how it was called."""

    def __init__(self) -> None:
        self.calls: list[object] = []
        self.last_redetected = False

    def track(self, image: np.ndarray, encoding: str, search_regions: object = None) -> list:
        self.calls.append(search_regions)
        self.last_redetected = True  # nothing tracked: the palm detector runs
        return []

    def reset(self) -> None:
        pass


def test_guided_pipeline_skips_only_confident_empty_frames_and_searches_regions() -> None:
    det = CountingDetector()
    pipe = EgocentricHandPipeline(det, full_search_interval=4)  # type: ignore[arg-type]
    intr = CameraIntrinsics(render.EgocentricCamera().k)
    image, pose = np.zeros((360, 480, 3), np.uint8), np.eye(4)
    out_of_view = SearchPlan((None, None), True, (True, True))
    skipped = []
    for _ in range(8):
        hands, _ = pipe.process(image, "bgr8", intr, pose, out_of_view)
        assert hands == []
        skipped.append(pipe.skipped)
    assert skipped == [True, True, True, False] * 2  # a whole-frame search every 4th frame
    pipe.process(image, "bgr8", intr, pose, None)  # no guide: always searched
    assert not pipe.skipped
    box = ImageRoi(10, 20, 110, 140, (60.0, 80.0), 0.5)
    pipe.process(image, "bgr8", intr, pose, SearchPlan((box, None), False, (True, True)))
    assert not pipe.skipped and det.calls[-1] == [box]
    assert len(det.calls) == 2 + 1 + 1
