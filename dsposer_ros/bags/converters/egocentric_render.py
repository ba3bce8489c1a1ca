"""Rendering of the egocentric test bag: a virtual headset camera, a floor and wall, and a real
hand photo composited at each projected ground-truth wrist (see egocentric.py for the bag)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import cv2
import numpy as np

from dsposer_ros.detection.lift import optical_pose_from_body, project
from dsposer_ros.errors import BagError, DataError
from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.resources import REPO_ROOT

TOPIC_IMAGE: Final = "/camera/image_raw/compressed"
TOPIC_HANDS_IN_IMAGE: Final = "/ground_truth/hands_in_image"
CAMERA_FRAME: Final = "camera"
OPTICAL_FRAME: Final = "camera_optical"
DEFAULT_TAKE: Final = "dataset-1_bow_sad_001"
# log time of images and camera_info after their stamp (a camera's delivery latency; < 1 frame),
# so that a player publishes each frame's head pose before its image
IMAGE_LATENCY_NS: Final = 10_000_000
DEFAULT_PHOTO: Final = REPO_ROOT.parent / "shared" / "data" / "hand-images" / "handSrc.jpg"

# handSrc.jpg (640x480, an open LEFT palm, fingers pointing +x, wrist at the left border).
# Keypoints of MediaPipe's hand landmark model on the unmodified photo (HandKeypointDetector.detect;
# checked in test/bags/test_egocentric.py): wrist (0), middle-finger MCP (9) and tip (12), pixels.
PHOTO_SIZE: Final = (640, 480)
PHOTO_WRIST: Final = np.array([2.6, 265.5])
PHOTO_MIDDLE_MCP: Final = np.array([281.2, 252.9])
PHOTO_MIDDLE_TIP: Final = np.array([527.6, 257.9])
PHOTO_HAND_LENGTH_PX: Final = float(np.linalg.norm(PHOTO_MIDDLE_TIP - PHOTO_WRIST))
# |keypoint 12 - keypoint 0| of the model's metric 3D keypoints on this photo (0.180 mirrored)
PHOTO_MODEL_HAND_LENGTH_M: Final = 0.173


@dataclass(frozen=True)
class EgocentricCamera:
    """Virtual headset camera: pinhole, no distortion, body frame x forward / y left / z up.

    Defaults: 480x360, 90 deg horizontal field of view (fx = fy = 240 px, 73.7 deg vertical),
    10 cm in front of and 8 cm above the headset origin (the head joint at the top of the neck),
    pitched 35 deg down, as headset tracking cameras look down to see the hands.
    """

    width: int = 480
    height: int = 360
    hfov_deg: float = 90.0
    pitch_down_deg: float = 35.0
    offset: tuple[float, float, float] = (0.10, 0.0, 0.08)

    @property
    def k(self) -> np.ndarray:
        f = 0.5 * self.width / np.tan(np.deg2rad(self.hfov_deg) / 2)
        return np.array([[f, 0.0, self.width / 2], [0.0, f, self.height / 2], [0.0, 0.0, 1.0]])

    @property
    def camera_in_head(self) -> np.ndarray:
        """x y z qx qy qz qw, the hand_detection node's ``video.camera_in_head``."""
        # +pitch about the headset's y axis: its x axis tilts down
        half = np.deg2rad(self.pitch_down_deg) / 2
        return np.array([*self.offset, 0.0, np.sin(half), 0.0, np.cos(half)])

    def t_head_camera(self) -> np.ndarray:
        q = self.camera_in_head
        t = np.eye(4)
        t[:3, :3] = quat_to_matrix(q[3:])
        t[:3, 3] = q[:3]
        return t

    def t_world_optical(self, head_position: np.ndarray, head_quat: np.ndarray) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = quat_to_matrix(np.asarray(head_quat, float))
        t[:3, 3] = head_position
        return optical_pose_from_body(t @ self.t_head_camera())


@dataclass
class HandSprite:
    """A cut-out hand photo: BGR pixels, alpha in [0, 1], and where its wrist and fingers are."""

    bgr: np.ndarray
    alpha: np.ndarray
    wrist: np.ndarray  # pixels
    direction: np.ndarray  # unit vector wrist -> middle MCP, pixels
    length_px: float  # wrist -> middle fingertip

    def mirrored(self) -> HandSprite:
        w = self.bgr.shape[1]
        return HandSprite(
            self.bgr[:, ::-1].copy(), self.alpha[:, ::-1].copy(),
            np.array([w - 1 - self.wrist[0], self.wrist[1]]),
            self.direction * np.array([-1.0, 1.0]), self.length_px,
        )  # fmt: skip


def hand_sprite(photo: Path = DEFAULT_PHOTO) -> HandSprite:
    """Cut the hand out of handSrc.jpg: skin is redder than the grey table (R - B > 12),
    cleaned by morphology, largest component kept, edge feathered over ~2 px."""
    bgr = cv2.imread(str(photo), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(f"cannot read the hand photo {photo}")
    if (bgr.shape[1], bgr.shape[0]) != PHOTO_SIZE:
        raise DataError(f"{photo} is {bgr.shape[1]}x{bgr.shape[0]}, expected {PHOTO_SIZE}")
    red = bgr[..., 2].astype(np.int16) - bgr[..., 0].astype(np.int16)
    mask = (red > 12).astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask)
    if n < 2:
        raise DataError(f"no hand found by colour in {photo}")
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    alpha = cv2.GaussianBlur((labels == biggest).astype(np.float32), (5, 5), 1.0)
    d = PHOTO_MIDDLE_MCP - PHOTO_WRIST
    return HandSprite(bgr, alpha, PHOTO_WRIST.copy(), d / np.linalg.norm(d), PHOTO_HAND_LENGTH_PX)


@dataclass(frozen=True)
class Placement:
    """Where one hand is drawn in one frame."""

    side: int  # 0 left, 1 right
    wrist_px: np.ndarray  # (2,) projected GT wrist
    depth: float  # optical z of the GT wrist, metres
    angle: float  # image angle of the finger direction (rad, atan2(dy, dx))
    scale: float  # photo pixels -> image pixels
    in_image: float  # share of the sprite's alpha inside the image


def place_hand(side: int, wrist_w: np.ndarray, elbow_w: np.ndarray, t_world_optical: np.ndarray,
               camera: EgocentricCamera, sprite: HandSprite, hand_length_m: float,
               near: float = 0.1) -> Placement | None:
    """The hand's placement, or None when its wrist is behind / nearer than ``near``."""
    r, c = t_world_optical[:3, :3], t_world_optical[:3, 3]
    pw, pe = r.T @ (wrist_w - c), r.T @ (elbow_w - c)
    if pw[2] < near:
        return None
    k = camera.k
    uw = project(pw[None], k)[0]
    if pe[2] > 0.02:
        d = uw - project(pe[None], k)[0]
    else:  # elbow behind the camera: the forearm's direction in the image plane
        d = (pw - pe)[:2]
    angle = float(np.arctan2(d[1], d[0])) if np.linalg.norm(d) > 1e-6 else -np.pi / 2
    scale = k[0, 0] * hand_length_m / pw[2] / sprite.length_px
    return Placement(side, uw, float(pw[2]), angle, float(scale), 0.0)


def _sprite_to_image(p: Placement, sprite: HandSprite) -> np.ndarray:
    """2x3 affine map from sprite pixels to image pixels."""
    rot = p.angle - float(np.arctan2(sprite.direction[1], sprite.direction[0]))
    cs, sn = np.cos(rot) * p.scale, np.sin(rot) * p.scale
    a = np.array([[cs, -sn], [sn, cs]])
    return np.hstack([a, (p.wrist_px - a @ sprite.wrist)[:, None]])


def composite(image: np.ndarray, p: Placement, sprite: HandSprite) -> float:
    """Paste the sprite into ``image`` (in place); returns the share of its alpha in the image."""
    h, w = image.shape[:2]
    mat = _sprite_to_image(p, sprite)
    # bounding box of the warped sprite, in image pixels
    sh, sw = sprite.alpha.shape
    corners = np.array([[0, 0, 1], [sw, 0, 1], [sw, sh, 1], [0, sh, 1]], float) @ mat.T
    x0, y0 = np.floor(corners.min(0)).astype(int)
    x1, y1 = np.ceil(corners.max(0)).astype(int)
    total = float(sprite.alpha.sum()) * p.scale**2
    bx0, by0, bx1, by1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if bx1 <= bx0 or by1 <= by0 or total <= 0:
        return 0.0
    # shrink first (area filter), then rotate and place: no aliasing of the 4x-larger photo
    small = max(1, round(sw * p.scale)), max(1, round(sh * p.scale))
    s_bgr = cv2.resize(sprite.bgr, small, interpolation=cv2.INTER_AREA)
    s_alpha = cv2.resize(sprite.alpha, small, interpolation=cv2.INTER_AREA)
    fx, fy = small[0] / sw, small[1] / sh
    mat_small = mat.copy()
    mat_small[:, 0] /= fx
    mat_small[:, 1] /= fy
    mat_small[:, 2] -= (bx0, by0)
    size = (bx1 - bx0, by1 - by0)
    bgr = cv2.warpAffine(s_bgr, mat_small, size, flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)
    alpha = cv2.warpAffine(s_alpha, mat_small, size, flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)[..., None]
    roi = image[by0:by1, bx0:bx1].astype(np.float32)
    image[by0:by1, bx0:bx1] = np.clip(alpha * bgr + (1 - alpha) * roi + 0.5, 0, 255).astype(
        np.uint8)
    return float(min(1.0, alpha.sum() / total))


def render_background(camera: EgocentricCamera, t_world_optical: np.ndarray) -> np.ndarray:
    """Floor (z = 0) with 0.5 m tiles, fading into a wall colour with distance; above the
    horizon a wall with panels every 20 deg of azimuth. BGR uint8."""
    w, h = camera.width, camera.height
    k_inv = np.linalg.inv(camera.k)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ k_inv.T @ t_world_optical[:3, :3].T
    c = t_world_optical[:3, 3]
    dz = rays[..., 2]
    floor = dz < -1e-3
    t = np.where(floor, -c[2] / np.where(floor, dz, -1.0), 0.0)
    x, y = c[0] + t * rays[..., 0], c[1] + t * rays[..., 1]
    checker = ((np.floor(x / 0.5) + np.floor(y / 0.5)) % 2)[..., None]
    tile = np.where(checker > 0, np.array([120.0, 118.0, 105.0]), np.array([92.0, 96.0, 88.0]))
    wall_base = np.array([188.0, 196.0, 200.0])
    azimuth = np.degrees(np.arctan2(rays[..., 1], rays[..., 0]))
    panel = ((np.floor(azimuth / 20.0) % 2) * 14.0)[..., None]
    elev = np.clip(dz / np.linalg.norm(rays, axis=-1), 0, 1)[..., None]
    wall = wall_base - panel - 40.0 * elev
    fade = np.clip(t / 8.0, 0, 1)[..., None]
    out = np.where(floor[..., None], (1 - fade) * tile + fade * (wall_base - 20.0), wall)
    return np.clip(out, 0, 255).astype(np.uint8)


@dataclass
class FrameRender:
    image: np.ndarray
    placements: list[Placement] = field(default_factory=list)


def render_frame(camera: EgocentricCamera, head_position: np.ndarray, head_quat: np.ndarray,
                 wrists: np.ndarray, elbows: np.ndarray, sprites: tuple[HandSprite, HandSprite],
                 hand_length_m: float) -> FrameRender:
    """One camera image with the hands (wrists, elbows (2, 3) world) composited."""
    t_wo = camera.t_world_optical(head_position, head_quat)
    image = render_background(camera, t_wo)
    placed = [place_hand(s, wrists[s], elbows[s], t_wo, camera, sprites[s], hand_length_m)
              for s in (0, 1)]
    out = []
    for p in sorted((p for p in placed if p is not None), key=lambda p: -p.depth):
        share = composite(image, p, sprites[p.side])
        if share > 0:
            out.append(Placement(p.side, p.wrist_px, p.depth, p.angle, p.scale, share))
    return FrameRender(image, sorted(out, key=lambda p: p.side))


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise BagError("jpeg encoding failed")
    return buf.tobytes()
