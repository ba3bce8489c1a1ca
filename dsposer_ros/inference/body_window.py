"""One imputed window -> bodies of its frames, with the generator behind `load_body_generator`
(numpy only; the streaming around it is inference/body_stream.py).

Head features: the imputation node computes a window's 18-D head features with one
`HeadSignalStream` over its frames, so a frame's velocities are relative to the frame before it,
and the first frame after a reset has zero velocity. `window_head_features` gives the same from
the head poses of the window's stamps plus the pose of the frame before the window (None after a
reset).

Windows shorter than the generator's T_w (the imputer's first windows after a reset) are padded at
the front by repeating their first frame, with the padded hands unobserved, as the imputer pads;
outputs cover only the frames given. Longer windows keep their newest T_w frames.

Border blending: consecutive windows are generated separately, so the new window's body at the
frame last published from the previous window (the border) differs from what was published. With
`blend_frames` K > 0, the difference of the local joint rotations (6D) at the border is added to
the new window's frames after it with a weight falling linearly from K / (K + 1) to 1 / (K + 1),
then FK with the wearer's bones: the published stream is continuous at the border and bone lengths
stay exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.data.body_repr import forward_kinematics, local_rotations
from dsposer_ros.errors import ModelError
from dsposer_ros.geometry import matrix_to_rot6d, rot6d_to_matrix
from dsposer_ros.inference.body_generator import BodyWindowGenerator
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.signals.tracking import head_signal_from_poses


@dataclass(frozen=True)
class WindowBodies:
    """Bodies of one window's (newest) frames (world frame): stamps (T,) ns, joints_m (T, 22, 3),
    rotations (T, 22, 3, 3) global, position_std_m (T, 22); context for the next window."""

    stamps_ns: np.ndarray
    joints_m: np.ndarray
    rotations: np.ndarray
    position_std_m: np.ndarray
    num_samples: int
    context: Any = None


def window_head_features(
    positions: np.ndarray,
    quats_xyzw: np.ndarray,
    prev_position: np.ndarray | None = None,
    prev_quat_xyzw: np.ndarray | None = None,
) -> np.ndarray:
    """(T, 3) positions + (T, 4) quaternions of the window's frames -> (T, 18) head features as
    the imputation node computed them; prev_*: the frame before the window (None: a reset)."""
    if prev_position is None or prev_quat_xyzw is None:
        return head_signal_from_poses(positions, quats_xyzw)
    p = np.concatenate([np.asarray(prev_position)[None], positions])
    q = np.concatenate([np.asarray(prev_quat_xyzw)[None], quats_xyzw])
    return head_signal_from_poses(p, q)[1:]


def _pad(array: np.ndarray, n_pad: int) -> np.ndarray:
    return np.concatenate([np.repeat(array[:1], n_pad, 0), array], 0) if n_pad else array


def generate_window(
    generator: BodyWindowGenerator,
    stamps_ns: np.ndarray,
    head: np.ndarray,
    imputed: ImputedHands,
    offsets_m: np.ndarray,
    rng: np.random.Generator | None,
    context: Any = None,
    shift: int = 0,
    newest: int | None = None,
) -> WindowBodies:
    """Stamps (T,), head (T, 18) and imputed hands (T, 2, D) of one window -> bodies of its
    newest min(T, T_w) frames, or of its newest `newest` frames only (what a stream still has to
    publish; decoding them alone saves most of the forward kinematics). ModelError when the
    generator fails or returns non-finite or misshapen bodies."""
    t, length = head.shape[0], int(generator.window)
    keep = slice(max(0, t - length), t)
    n_pad = max(0, length - (keep.stop - keep.start))
    hands = ImputedHands(
        _pad(imputed.mean[keep], n_pad)[None],
        _pad(imputed.aleatoric[keep], n_pad)[None],
        _pad(imputed.epistemic[keep], n_pad)[None],
        np.concatenate([np.zeros((n_pad, 2), bool), imputed.observed[keep]])[None],
    )
    head_in = _pad(np.asarray(head)[keep], n_pad)[None].astype(np.float32)
    n = keep.stop - keep.start
    if newest is not None:
        n = max(1, min(int(newest), n))
    out = generator.generate(head_in, hands, offsets_m[None], rng, context, shift, newest=n)
    joints = np.asarray(out.joints_m, np.float64)[0, -n:]
    rotations = np.asarray(out.rotations, np.float64)[0, -n:]
    std = np.asarray(out.position_std_m, np.float64)[0, -n:]
    if (
        joints.shape != (n, skeleton.NUM_JOINTS, 3)
        or rotations.shape != (n, skeleton.NUM_JOINTS, 3, 3)
        or std.shape != (n, skeleton.NUM_JOINTS)
    ):
        raise ModelError(f"generator returned joints {joints.shape}, rotations {rotations.shape}")
    if not (np.all(np.isfinite(joints)) and np.all(np.isfinite(rotations))):
        raise ModelError("generator returned non-finite bodies")
    return WindowBodies(
        np.asarray(stamps_ns)[keep][-n:], joints, rotations, std, int(out.num_samples),
        out.context,
    )  # fmt: skip


def place_on_head(
    local: np.ndarray, offsets_m: np.ndarray, head_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (..., 22, 3, 3) (the root's global) -> joints (..., 22, 3) with the head
    joint on head_m (..., 3), and global rotations (..., 22, 3, 3)."""
    pos, glob = forward_kinematics(local, np.zeros((*local.shape[:-3], 3)), offsets_m)
    return pos - pos[..., skeleton.HEAD : skeleton.HEAD + 1, :] + head_m[..., None, :], glob


def blend_border(
    bodies: WindowBodies,
    border_index: int,
    published_rotations: np.ndarray,
    offsets_m: np.ndarray,
    frames: int,
) -> WindowBodies:
    """Fade the new window's disagreement at its frame `border_index` with what was published
    there (published_rotations (22, 3, 3) global) into its next `frames` frames; the head joint
    stays where the window put it."""
    first = border_index + 1
    last = min(len(bodies.stamps_ns), first + frames)
    if frames <= 0 or first >= last:
        return bodies
    local6 = matrix_to_rot6d(local_rotations(bodies.rotations[border_index:last]))  # (n+1, 22, 6)
    delta = matrix_to_rot6d(local_rotations(published_rotations)) - local6[0]
    weights = 1.0 - np.arange(1, last - first + 1) / (frames + 1)
    blended = rot6d_to_matrix(local6[1:] + weights[:, None, None] * delta[None])
    head = bodies.joints_m[first:last, skeleton.HEAD]
    joints_b, rot_b = place_on_head(blended, offsets_m, head)
    joints, rotations = bodies.joints_m.copy(), bodies.rotations.copy()
    joints[first:last], rotations[first:last] = joints_b, rot_b
    return WindowBodies(
        bodies.stamps_ns, joints, rotations, bodies.position_std_m, bodies.num_samples,
        bodies.context,
    )  # fmt: skip
