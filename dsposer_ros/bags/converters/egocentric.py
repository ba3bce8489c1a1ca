"""Egocentric test bag with real pixels: a real hand photo composited into a virtual headset camera.

    python -m dsposer_ros.bags.converters.egocentric --take dataset-1_bow_sad_001 \\
        --out bags/bandai_test_egocentric

For every frame of a held-out Bandai take, a pinhole camera rigidly attached to the headset
(/hmd/pose; pose in the headset frame = ``EgocentricCamera.camera_in_head``) renders a textured
floor and wall; a real open palm (handSrc.jpg, ../shared/data/hand-images, Apache-2.0/BSD, from
Debian's opencv-doc) is cut out by colour and pasted, as a billboard facing the camera, at the
projected ground-truth wrist of each hand in view: the photo's wrist keypoint (PHOTO_WRIST) lands
exactly on the projected wrist, the photo's wrist -> middle-fingertip length (PHOTO_HAND_LENGTH_PX)
becomes ``hand_length_m`` at the wrist's depth, the fingers point along the projected forearm
(elbow -> wrist), and the right hand is the mirrored photo. The nearer hand is drawn last.

What a detector should find: the wrist keypoint exactly at the GT wrist's projection (by
construction, up to the detector's own keypoint noise on a rescaled photo); the hand flat at the
wrist's depth. A lift that assumes a hand of length L_model puts the wrist at depth
z * L_model / hand_length_m along the right ray: MediaPipe's metric keypoints of this photo have
wrist -> middle fingertip = 0.173 m (measured, PHOTO_MODEL_HAND_LENGTH_M), i.e. about 4 % short
of the default 0.18 m.

Topics: /camera/image_raw/compressed (sensor_msgs/CompressedImage, jpeg, frame ``camera_optical``),
/camera/camera_info, /hmd/pose, /tf (world -> head, and head -> camera), /ground_truth/hands,
/ground_truth/body (copied from the take, same stamps as make_bundled's bags) and
/ground_truth/hands_in_image (HandObservations, SOURCE_GROUND_TRUTH: visible = some of that hand
was composited, confidence = share of the hand photo's area inside the image, 1.0 = fully in view;
wrist pose = the GT wrist).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from dsposer_ros import skeleton as sk
from dsposer_ros.bags import messages as m
from dsposer_ros.bags.converters.common import (
    HEAD_FRAME,
    TOPIC_CAMERA_INFO,
    TOPIC_GT_BODY,
    TOPIC_GT_HANDS,
    TOPIC_HMD_POSE,
    TOPIC_TF,
    WORLD,
)
from dsposer_ros.bags.converters.egocentric_render import (
    CAMERA_FRAME,
    DEFAULT_PHOTO,
    DEFAULT_TAKE,
    IMAGE_LATENCY_NS,
    OPTICAL_FRAME,
    TOPIC_HANDS_IN_IMAGE,
    TOPIC_IMAGE,
    EgocentricCamera,
    encode_jpeg,
    hand_sprite,
    render_frame,
)
from dsposer_ros.bags.io import BagWriter
from dsposer_ros.detection.lift import optical_pose_from_body
from dsposer_ros.errors import BagError, DataError
from dsposer_ros.geometry import quat_to_matrix


def convert_egocentric(take: str, output_bag: Path, *, camera: EgocentricCamera | None = None,
                       hand_length_m: float = 0.18, quality: int = 75,
                       photo: Path = DEFAULT_PHOTO, cache_dir: str | Path | None = None,
                       max_frames: int | None = None, overwrite: bool = False) -> dict[str, float]:
    """Write the egocentric bag of one test-split take; returns a summary (frames, sizes)."""
    from dsposer_ros.bags.converters.make_bundled import chain_takes

    camera = camera or EgocentricCamera()
    track, _, _ = chain_takes((take,), cache_dir)
    if track.body_position is None:
        raise DataError(f"{take}: no body joints, cannot orient the hands")
    n = track.num_frames if max_frames is None else min(max_frames, track.num_frames)
    stamps = track.stamps()
    left = hand_sprite(photo)
    sprites = (left, left.mirrored())
    elbows = track.body_position[:, [sk.JOINT_NAMES.index("left_elbow"),
                                     sk.JOINT_NAMES.index("right_elbow")]]
    types = m.get_typestore().types
    image_bytes = 0
    counts = {"full": [0, 0], "partial": [0, 0]}
    with BagWriter(output_bag, overwrite=overwrite) as w:
        for topic, msgtype in (
            (TOPIC_HMD_POSE, "geometry_msgs/msg/PoseStamped"),
            (TOPIC_TF, "tf2_msgs/msg/TFMessage"),
            (TOPIC_CAMERA_INFO, "sensor_msgs/msg/CameraInfo"),
            (TOPIC_IMAGE, "sensor_msgs/msg/CompressedImage"),
            (TOPIC_GT_HANDS, "dsposer_msgs/msg/HandObservations"),
            (TOPIC_HANDS_IN_IMAGE, "dsposer_msgs/msg/HandObservations"),
            (TOPIC_GT_BODY, "dsposer_msgs/msg/BodyPose"),
        ):
            w.add_topic(topic, msgtype)
        cam = camera.camera_in_head
        for i in range(n):
            t = int(stamps[i])
            pos, quat = track.head_position[i], track.head_quat[i]
            wrists = track.wrist_position[i]
            frame = render_frame(camera, pos, quat, wrists, elbows[i], sprites, hand_length_m)
            w.write(TOPIC_HMD_POSE, m.pose_stamped(t, WORLD, pos, quat), t)
            w.write(TOPIC_TF, m.tf_message([
                m.transform_stamped(t, WORLD, HEAD_FRAME, pos, quat),
                m.transform_stamped(t, HEAD_FRAME, CAMERA_FRAME, cam[:3], cam[3:]),
            ]), t)  # fmt: skip
            wq = None if track.wrist_quat is None else track.wrist_quat[i]
            gt = [m.hand_observation(True, m.SOURCE_GROUND_TRUTH, wrists[h],
                                     None if wq is None else wq[h]) for h in (0, 1)]
            w.write(TOPIC_GT_HANDS, m.hand_observations(t, WORLD, *gt), t)
            shares = {p.side: p.in_image for p in frame.placements}
            seen = [m.hand_observation(h in shares, m.SOURCE_GROUND_TRUTH, wrists[h],
                                       None if wq is None else wq[h], shares.get(h, 0.0))
                    for h in (0, 1)]  # fmt: skip
            w.write(TOPIC_HANDS_IN_IMAGE, m.hand_observations(t, WORLD, *seen), t)
            for h, share in shares.items():
                counts["full" if share >= 0.999 else "partial"][h] += 1
            bq = None if track.body_quat is None else track.body_quat[i]
            w.write(TOPIC_GT_BODY, m.body_pose(t, WORLD, track.body_position[i], bq), t)
            t_image = t + IMAGE_LATENCY_NS  # recorded when it arrived; stamp = exposure
            w.write(TOPIC_CAMERA_INFO,
                    m.camera_info(t, OPTICAL_FRAME, camera.k, camera.width, camera.height), t_image)
            data = encode_jpeg(frame.image, quality)
            image_bytes += len(data)
            img = types["sensor_msgs/msg/CompressedImage"](
                header=m.header(t, OPTICAL_FRAME), format="jpeg",
                data=np.frombuffer(data, np.uint8),
            )  # fmt: skip
            w.write(TOPIC_IMAGE, img, t_image)
    size = sum(f.stat().st_size for f in Path(output_bag).rglob("*") if f.is_file())
    return {
        "frames": n, "bag_bytes": size, "image_bytes_per_frame": image_bytes / max(n, 1),
        "left_full": counts["full"][0], "right_full": counts["full"][1],
        "left_partial": counts["partial"][0], "right_partial": counts["partial"][1],
    }  # fmt: skip


def read_hands_in_image(bag: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamps (F,), share in image (F, 2) (0 = not composited), GT wrists (F, 2, 3)) of a bag."""
    from dsposer_ros.bags.io import BagReader

    stamps, shares, wrists = [], [], []
    with BagReader(bag) as r:
        for _, msg in r.decoded([TOPIC_HANDS_IN_IMAGE]):
            stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            hands = (msg.left, msg.right)
            shares.append([h.confidence if h.visible else 0.0 for h in hands])
            wrists.append([[h.wrist_pose.position.x, h.wrist_pose.position.y,
                            h.wrist_pose.position.z] for h in hands])
    return np.array(stamps, np.int64), np.array(shares), np.array(wrists)


def _bag_frames(bag: Path) -> tuple[list[np.ndarray], dict[int, np.ndarray], np.ndarray,
                                     np.ndarray]:
    """Decoded images, T_world_optical per stamp (from /hmd/pose and /tf head -> camera), K and
    the (width, height) of a bag written by convert_egocentric."""
    from dsposer_ros.bags.io import BagReader

    images: list[np.ndarray] = []
    heads: dict[int, np.ndarray] = {}
    t_head_camera, k, size = None, None, None
    with BagReader(bag) as r:
        for bm, msg in r.decoded([TOPIC_IMAGE, TOPIC_HMD_POSE, TOPIC_TF, TOPIC_CAMERA_INFO]):
            if bm.topic == TOPIC_IMAGE:
                images.append(cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR))
            elif bm.topic == TOPIC_HMD_POSE:
                p, q = msg.pose.position, msg.pose.orientation
                t = np.eye(4)
                t[:3, :3] = quat_to_matrix(np.array([q.x, q.y, q.z, q.w]))
                t[:3, 3] = p.x, p.y, p.z
                heads[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = t
            elif bm.topic == TOPIC_TF and t_head_camera is None:
                for tf in msg.transforms:
                    if tf.child_frame_id == CAMERA_FRAME:
                        tr, q = tf.transform.translation, tf.transform.rotation
                        t_head_camera = np.eye(4)
                        t_head_camera[:3, :3] = quat_to_matrix(np.array([q.x, q.y, q.z, q.w]))
                        t_head_camera[:3, 3] = tr.x, tr.y, tr.z
            elif k is None:
                k, size = np.asarray(msg.k, float).reshape(3, 3), np.array([msg.width, msg.height])
    if t_head_camera is None or k is None:
        raise BagError(f"{bag}: no head -> camera transform or camera_info")
    poses = {s: optical_pose_from_body(t @ t_head_camera) for s, t in heads.items()}
    return images, poses, k, size


def evaluate_bag(bag: Path, *, guided: str = "off", lag_frames: int = 1, sigma_m: float = 0.05,
                 seed: int = 0, full_search_interval: int = 10, search_regions: bool = False
                 ) -> dict[str, float]:
    """Run EgocentricHandPipeline (tracking) over the bag offline and score it against
    /ground_truth/hands_in_image. guided: "off" (whole-frame search) or "truth" (GuidedSearch fed a
    stand-in for the imputer: the GT wrist ``lag_frames`` earlier plus N(0, sigma_m^2) noise per
    axis, variance sigma_m^2, inflated like a live prediction of that age). Returns figures."""
    from dsposer_ros.detection.hand_detector import HandKeypointDetector
    from dsposer_ros.detection.lift import CameraIntrinsics
    from dsposer_ros.detection.pipeline import EgocentricHandPipeline, GuidedSearch

    stamps, share, truth = read_hands_in_image(bag)
    images, poses, k, size = _bag_frames(bag)
    if len(images) != len(stamps):
        raise BagError(f"{bag}: {len(images)} images but {len(stamps)} ground-truth frames")
    pipe = EgocentricHandPipeline(HandKeypointDetector.from_default(), tracking=True,
                                  full_search_interval=full_search_interval)
    intr = CameraIntrinsics(k)
    guide = GuidedSearch(search_regions=search_regions) if guided == "truth" else None
    if guided not in ("off", "truth"):
        raise ValueError(f"guided must be 'off' or 'truth', got {guided!r}")
    rng = np.random.default_rng(seed)
    n = len(images)
    found = np.zeros((n, 2), bool)
    err = np.full((n, 2), np.nan)
    times, skipped = np.zeros(n), 0
    for i, image in enumerate(images):
        t_wo = poses[int(stamps[i])]
        start = time.perf_counter()
        plan = None
        if guide is not None and i >= lag_frames:
            j = i - lag_frames
            mean = truth[j] + rng.normal(0.0, sigma_m, (2, 3))
            guide.update(stamps[j:j + 1], mean[None], np.full((1, 2, 3), sigma_m**2))
            plan = guide.plan(int(stamps[i]), intr, t_wo, (int(size[0]), int(size[1])))
        hands, _ = pipe.process(image, "bgr8", intr, t_wo, plan)
        times[i] = time.perf_counter() - start
        skipped += pipe.skipped
        for h in hands:
            found[i, h.side] = True
            err[i, h.side] = np.linalg.norm(h.lifted.wrist_position - truth[i, h.side])
    full, absent = share >= 0.999, share == 0
    empty = absent.all(axis=1)

    def stat(values: np.ndarray, fn: str) -> float:
        if not len(values):
            return float("nan")
        return float(np.mean(values) if fn == "mean" else np.percentile(values, fn))

    out: dict[str, float] = {"frames": n, "ms_per_frame": 1e3 * times.mean(),
                             "ms_per_frame_median": 1e3 * np.median(times),
                             "ms_per_empty_frame": 1e3 * stat(times[empty], "mean"),
                             "ms_per_frame_with_hands": 1e3 * stat(times[~empty], "mean"),
                             "empty_frames": int(empty.sum()), "skipped_frames": skipped}
    for side, name in ((0, "left"), (1, "right")):
        ok = full[:, side] & found[:, side]
        out[f"{name}_in_view"] = int(full[:, side].sum())
        out[f"{name}_recall"] = stat(found[full[:, side], side], "mean")
        out[f"{name}_partial_found"] = int(found[~full[:, side] & ~absent[:, side], side].sum())
        out[f"{name}_invented"] = int(found[absent[:, side], side].sum())
        out[f"{name}_err_median_cm"] = 100 * stat(err[ok, side], 50)
        out[f"{name}_err_p90_cm"] = 100 * stat(err[ok, side], 90)
    out["invented_on_empty_frames"] = int(found[empty].any(axis=1).sum())
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--take", default=DEFAULT_TAKE, help="a test-split Bandai take")
    p.add_argument("--out", type=Path, default=Path("bags/bandai_test_egocentric"))
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--photo", type=Path, default=DEFAULT_PHOTO)
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--hfov-deg", type=float, default=90.0)
    p.add_argument("--pitch-down-deg", type=float, default=35.0)
    p.add_argument("--hand-length", type=float, default=0.18,
                   help="wrist -> middle fingertip of the composited hand, metres")
    p.add_argument("--quality", type=int, default=75, help="jpeg quality")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--preview", type=Path, default=None, help="also write frame PNGs here")
    p.add_argument("--evaluate", type=Path, default=None, metavar="BAG",
                   help="instead of converting: run the detector over BAG and score it")
    p.add_argument("--guided", choices=("off", "truth"), default="off",
                   help="--evaluate: guided search with a GT stand-in for the imputer")
    p.add_argument("--lag-frames", type=int, default=1)
    p.add_argument("--sigma", type=float, default=0.05, help="--guided truth: noise, metres")
    p.add_argument("--regions", action="store_true",
                   help="--guided: also search the predicted boxes (default: only skip frames)")
    args = p.parse_args(argv)
    if args.evaluate is not None:
        figures = evaluate_bag(args.evaluate, guided=args.guided, lag_frames=args.lag_frames,
                               sigma_m=args.sigma, search_regions=args.regions)
        print(" ".join(f"{key}={value:.3g}" for key, value in figures.items()))
        return 0
    camera = EgocentricCamera(args.width, args.height, args.hfov_deg, args.pitch_down_deg)
    summary = convert_egocentric(
        args.take, args.out, camera=camera, hand_length_m=args.hand_length,
        quality=args.quality, photo=args.photo, cache_dir=args.cache_dir,
        max_frames=args.max_frames, overwrite=True,
    )  # fmt: skip
    print(f"{args.out}: {args.take}, camera_in_head {camera.camera_in_head.round(6).tolist()}, "
          f"K {camera.k.round(3).tolist()}")
    for key, value in summary.items():
        print(f"  {key}: {value:.0f}" if isinstance(value, float) else f"  {key}: {value}")
    if args.preview is not None:
        _preview(args.out, args.preview)
    return 0


def _preview(bag: Path, out: Path) -> None:
    from dsposer_ros.bags.io import BagReader

    out.mkdir(parents=True, exist_ok=True)
    with BagReader(bag) as r:
        for i, (_, msg) in enumerate(r.decoded([TOPIC_IMAGE])):
            if i % 10 == 0:
                image = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR)
                cv2.imwrite(str(out / f"frame{i:04d}.png"), image)


if __name__ == "__main__":
    raise SystemExit(main())
