"""Training / evaluation data: whole takes and fixed-length windows, split by take.

Split rule (fixed; never by window, so no take is in two splits):
  1. "heldout": every take whose style is in HELDOUT_STYLES ("elderly" in dataset 2, "old" in
     dataset 1): a motion style never seen in training, for the generalisation test.
  2. "unseen_content": every other take whose content is in UNSEEN_CONTENT (dance and fighting of
     dataset 1): whole content families never seen in training (the leave-content-out test).
  3. otherwise by a stable hash of the take name: h = int(sha256(name)[:8], 16) % 10;
     h == 0 -> "test", h == 1 -> "val", else "train" (about 80 / 10 / 10 %).
"all" selects every take.

Per frame (REP 103, metres, 30 fps, per-frame velocities):
  head (18): signals.tracking.head_signal of the headset pose; the headset frame is the head
    joint's frame times the rig alignment estimated from the training split's frames
    (signals.tracking.estimate_hmd_alignment).
  hands (2, D): D = 9 [wrist position m, 6D global wrist rotation] or 3 [position]; 0 = left.
  visible (2): 90 deg full-cone field of view around the headset's x axis (signals.visibility).
  joints (22, 3), joint_rot6d (22, 6): canonical global joint positions and rotations.
  head_pose (7): headset position + quaternion xyzw (what /hmd/pose carries).
Windows start at 0, stride, 2*stride, ... while a whole window fits; takes shorter than the
window give none.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.data.bandai import Corpus, load_corpus, parse_take_name
from dsposer_ros.geometry import matrix_to_quat, matrix_to_rot6d, quat_to_matrix
from dsposer_ros.signals.tracking import (
    HEAD_ROTVEL6D,
    HEAD_VELOCITY,
    IDENTITY_6D,
    HandRepr,
    estimate_hmd_alignment,
    hand_signal,
    head_signal,
)
from dsposer_ros.signals.visibility import FovConfig, hands_visible

SPLITS: Final = ("train", "val", "test", "heldout", "unseen_content")
HELDOUT_STYLES: Final = frozenset({"elderly", "old"})
# Motions unlike anything else in the data (no locomotion, no greeting): a model that has not seen
# them shows whether it learnt bodies or memorised content.
UNSEEN_CONTENT: Final = frozenset({"dance-short", "kick", "punch", "slash"})
ALIGNMENT_FRAME_STEP: Final = 5  # subsampling of the training frames for the rig alignment


def split_of(take_name: str) -> str:
    """The split of a take, by the rule in the module docstring."""
    info = parse_take_name(take_name)
    if info.style in HELDOUT_STYLES:
        return "heldout"
    if info.content in UNSEEN_CONTENT:
        return "unseen_content"
    h = int(hashlib.sha256(take_name.encode("utf-8")).hexdigest()[:8], 16) % 10
    return "test" if h == 0 else "val" if h == 1 else "train"


def _check_split(split: str) -> None:
    if split not in (*SPLITS, "all"):
        raise ValueError(f"split must be one of {', '.join((*SPLITS, 'all'))}; got {split!r}")


@dataclass(frozen=True)
class Take:
    """One whole take, per-frame arrays of length F (see module docstring for the layout)."""

    name: str
    content: str
    style: str
    fps: float
    head: np.ndarray  # (F, 18) float32
    hands: np.ndarray  # (F, 2, D) float32
    visible: np.ndarray  # (F, 2) bool
    joints: np.ndarray  # (F, 22, 3) float32 m
    joint_rot6d: np.ndarray  # (F, 22, 6) float32
    head_pose: np.ndarray  # (F, 7) float32 position m + quaternion xyzw
    joint_quat: np.ndarray  # (F, 22, 4) float32 global rotations xyzw

    @property
    def num_frames(self) -> int:
        return int(self.head.shape[0])


@dataclass(frozen=True)
class MotionWindows:
    """N windows of T frames. Shapes in the comments; float32 unless noted."""

    head: np.ndarray  # (N, T, 18)
    hands: np.ndarray  # (N, T, 2, D), D = 9 or 3
    visible: np.ndarray  # (N, T, 2) bool
    joints: np.ndarray  # (N, T, 22, 3) m
    joint_rot6d: np.ndarray  # (N, T, 22, 6)
    head_pose: np.ndarray  # (N, T, 7) position m + quaternion xyzw
    take: np.ndarray  # (N,) str
    start: np.ndarray  # (N,) int64 first frame of the window in its take
    hand_repr: str = "position_rot6d"
    fps: float = 30.0

    def __len__(self) -> int:
        return int(self.head.shape[0])


_CORPUS: dict[str, Corpus] = {}


def get_corpus(cache_dir: str | Path | None = None) -> Corpus:
    """The Bandai corpus (built on first use), kept in memory per cache directory."""
    key = str(cache_dir)
    if key not in _CORPUS:
        _CORPUS[key] = load_corpus(cache_dir=cache_dir)
    return _CORPUS[key]


def hmd_alignment(cache_dir: str | Path | None = None) -> np.ndarray:
    """The Bandai rig's headset alignment A (R_hmd = R_head_joint @ A), from the training split."""
    c = get_corpus(cache_dir)
    frames = np.concatenate(
        [np.arange(c.take_start[k], c.take_start[k] + c.take_len[k]) for k in _takes_in(c, "train")]
    )[::ALIGNMENT_FRAME_STEP]
    head_rot = quat_to_matrix(c.quats[frames, skeleton.HEAD])
    return estimate_hmd_alignment(head_rot, c.joints[frames].astype(np.float64))


def _takes_in(c: Corpus, split: str) -> list[int]:
    _check_split(split)
    return [k for k, name in enumerate(c.take) if split == "all" or split_of(str(name)) == split]


def _features(
    c: Corpus, takes: list[int], hand_repr: HandRepr, fov: FovConfig, alignment: np.ndarray
) -> dict[str, np.ndarray]:
    """Per-frame features of the given takes, concatenated in take order."""
    frames = np.concatenate(
        [np.arange(c.take_start[k], c.take_start[k] + c.take_len[k]) for k in takes]
    )
    lengths = c.take_len[takes]
    firsts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    joints = c.joints[frames]
    quats = c.quats[frames]
    rots = quat_to_matrix(quats)  # (F, 22, 3, 3) float64
    head_pos = joints[:, skeleton.HEAD].astype(np.float64)
    hmd_rot = rots[:, skeleton.HEAD] @ alignment
    head = head_signal(head_pos, hmd_rot)
    head[firsts, HEAD_ROTVEL6D] = IDENTITY_6D  # no predecessor at a take's first frame
    head[firsts, HEAD_VELOCITY] = 0.0
    wrists = list(skeleton.WRISTS)
    hands = hand_signal(joints[:, wrists], rots[:, wrists], hand_repr)
    visible = hands_visible(head_pos, hmd_rot, joints[:, wrists], fov)
    head_pose = np.concatenate([head_pos, matrix_to_quat(hmd_rot)], axis=-1)
    return {
        "head": head.astype(np.float32),
        "hands": hands.astype(np.float32),
        "visible": visible,
        "joints": joints.astype(np.float32),
        "joint_rot6d": matrix_to_rot6d(rots).astype(np.float32),
        "head_pose": head_pose.astype(np.float32),
        "joint_quat": quats.astype(np.float32),
        "firsts": firsts,
        "lengths": lengths,
    }


def load_takes(
    split: str,
    hand_repr: HandRepr = "position_rot6d",
    cache_dir: str | Path | None = None,
    fov: FovConfig | None = None,
) -> list[Take]:
    """Whole takes of a split (for streaming evaluation), in corpus order."""
    _check_split(split)
    c = get_corpus(cache_dir)
    takes = _takes_in(c, split)
    if not takes:
        return []
    f = _features(c, takes, hand_repr, fov or FovConfig(), hmd_alignment(cache_dir))
    out = []
    for k, first, length in zip(takes, f["firsts"], f["lengths"], strict=True):
        sl = slice(int(first), int(first + length))
        out.append(
            Take(
                name=str(c.take[k]),
                content=str(c.content[k]),
                style=str(c.style[k]),
                fps=float(c.fps[k]),
                head=f["head"][sl],
                hands=f["hands"][sl],
                visible=f["visible"][sl],
                joints=f["joints"][sl],
                joint_rot6d=f["joint_rot6d"][sl],
                head_pose=f["head_pose"][sl],
                joint_quat=f["joint_quat"][sl],
            )
        )
    return out


def load_windows(
    split: str,
    window: int = 40,
    stride: int = 20,
    hand_repr: HandRepr = "position_rot6d",
    cache_dir: str | Path | None = None,
    fov: FovConfig | None = None,
) -> MotionWindows:
    """Windows of ``window`` frames every ``stride`` frames from the takes of ``split``."""
    if window < 1 or stride < 1:
        raise ValueError(f"window and stride must be positive, got {window}, {stride}")
    _check_split(split)
    if hand_repr not in ("position_rot6d", "position"):
        raise ValueError(f"hand_repr must be 'position_rot6d' or 'position', got {hand_repr!r}")
    c = get_corpus(cache_dir)
    takes = _takes_in(c, split)
    f = (
        _features(c, takes, hand_repr, fov or FovConfig(), hmd_alignment(cache_dir))
        if takes
        else {}
    )
    starts, names, local = [], [], []
    for i, k in enumerate(takes):
        n = int(f["lengths"][i])
        s = np.arange(0, n - window + 1, stride, dtype=np.int64)
        starts.append(s + int(f["firsts"][i]))
        local.append(s)
        names.extend([str(c.take[k])] * len(s))
    first = np.concatenate(starts) if starts else np.zeros(0, dtype=np.int64)
    idx = first[:, None] + np.arange(window)[None, :]  # (N, T) rows of the feature arrays
    d = 9 if hand_repr == "position_rot6d" else 3

    def gather(key: str, shape: tuple[int, ...], dtype: type) -> np.ndarray:
        if not takes:
            return np.zeros((0, window, *shape), dtype=dtype)
        return f[key][idx]

    return MotionWindows(
        head=gather("head", (18,), np.float32),
        hands=gather("hands", (2, d), np.float32),
        visible=gather("visible", (2,), np.bool_),
        joints=gather("joints", (22, 3), np.float32),
        joint_rot6d=gather("joint_rot6d", (22, 6), np.float32),
        head_pose=gather("head_pose", (7,), np.float32),
        take=np.asarray(names, dtype=str),
        start=np.concatenate(local) if local else np.zeros(0, dtype=np.int64),
        hand_repr=hand_repr,
        fps=float(c.fps[takes[0]]) if takes else 30.0,
    )
