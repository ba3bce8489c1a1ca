"""AMASS takes (.npz) and SMPL / SMPL+H body models -> canonical joints in REP 103.

A take holds ``poses`` (N, 3 * J) axis-angle (SMPL+H: J = 52, 156 values), ``trans`` (N, 3) m,
``betas``, ``gender`` and ``mocap_framerate``. Joint positions need a body model the user supplies
(licence-gated, never shipped): a .npz (or a .pkl readable without chumpy) with ``v_template``
(V, 3), ``J_regressor`` (J, V), ``kintree_table`` (2, J), ``shapedirs`` (V, 3, B) and ``weights``.

Forward kinematics on the joints only (no skinning): rest joints J = J_regressor @ (v_template +
shapedirs @ betas); R_j = R_parent @ exp(pose_j); p_j = p_parent + R_parent (J_j - J_parent);
p_root = J_root + trans. The first 22 SMPL joints are the canonical skeleton, in the same order.
AMASS's world is z up, so the default conversion to REP 103 is the identity (no fixed forward).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.data import resample
from dsposer_ros.data.bvh import forward_kinematics
from dsposer_ros.errors import DataError
from dsposer_ros.geometry import axis_angle_to_matrix, frame_change

MODEL_KEYS = ("v_template", "J_regressor", "kintree_table", "shapedirs", "weights")


@dataclass(frozen=True)
class BodyModel:
    """What FK needs of an SMPL-family model. parents (J,) with -1 at the root."""

    v_template: np.ndarray  # (V, 3)
    j_regressor: np.ndarray  # (J, V)
    parents: np.ndarray  # (J,)
    shapedirs: np.ndarray  # (V, 3, B)
    source: str

    @property
    def num_joints(self) -> int:
        return int(self.parents.shape[0])

    def rest_joints(self, betas: np.ndarray) -> np.ndarray:
        """(J, 3) rest-pose joint positions for shape ``betas`` (extra or missing betas: cut/0)."""
        nb = min(len(betas), self.shapedirs.shape[-1])
        verts = self.v_template + self.shapedirs[..., :nb] @ np.asarray(
            betas[:nb], dtype=np.float64
        )
        return self.j_regressor @ verts


def _dense(x: object) -> np.ndarray:
    if hasattr(x, "toarray"):  # scipy.sparse (SMPL .pkl J_regressor)
        return np.asarray(x.toarray(), dtype=np.float64)  # type: ignore[attr-defined]
    return np.asarray(x, dtype=np.float64)


def load_body_model(path: str | Path) -> BodyModel:
    """Read an SMPL / SMPL+H model file (.npz or .pkl); DataError naming what is missing."""
    path = Path(path)
    try:
        if path.suffix == ".pkl":
            with path.open("rb") as f:
                raw = pickle.load(f, encoding="latin1")  # the user-supplied model file
        else:
            with np.load(path, allow_pickle=True) as z:
                raw = {k: z[k] for k in z.files}
    except ModuleNotFoundError as err:
        raise DataError(f"{path}: needs {err.name} to unpickle; convert the model to .npz") from err
    except (OSError, ValueError, pickle.UnpicklingError, EOFError) as err:
        raise DataError(f"{path}: cannot read body model: {err}") from err
    missing = [k for k in MODEL_KEYS if k not in raw]
    if missing:
        raise DataError(f"{path}: body model lacks {missing}")
    kintree = np.asarray(raw["kintree_table"]).astype(np.int64)
    parents = kintree[0].copy()
    parents[0] = -1
    if kintree.shape[1] < skeleton.NUM_JOINTS:
        raise DataError(f"{path}: body model has {kintree.shape[1]} joints, need at least 22")
    if np.any(parents[1:] >= np.arange(1, len(parents))):
        raise DataError(f"{path}: kintree_table does not list parents before children")
    shapedirs = _dense(raw["shapedirs"])
    v_template = _dense(raw["v_template"])
    jreg = _dense(raw["J_regressor"])
    if jreg.shape != (len(parents), len(v_template)) or shapedirs.shape[:2] != v_template.shape:
        raise DataError(f"{path}: inconsistent shapes J_regressor {jreg.shape}, v_template "
                        f"{v_template.shape}, shapedirs {shapedirs.shape}")  # fmt: skip
    return BodyModel(v_template, jreg, parents, shapedirs, str(path))


@dataclass(frozen=True)
class AmassTake:
    source: str
    poses: np.ndarray  # (N, 3 * J)
    trans: np.ndarray  # (N, 3)
    betas: np.ndarray
    gender: str
    fps: float


def load_amass_take(path: str | Path) -> AmassTake:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise DataError(f"{path}: cannot read AMASS take: {err}") from err
    missing = [k for k in ("poses", "trans", "betas", "mocap_framerate") if k not in data]
    if missing:
        raise DataError(f"{path}: AMASS take lacks {missing}")
    poses = np.asarray(data["poses"], dtype=np.float64)
    trans = np.asarray(data["trans"], dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] % 3 or trans.shape != (poses.shape[0], 3):
        raise DataError(f"{path}: poses {poses.shape} / trans {trans.shape} do not match")
    for name, arr in (("poses", poses), ("trans", trans)):
        if not np.isfinite(arr).all():
            frame = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise DataError(f"{path}: non-finite values in {name}, first at frame {frame}")
    gender = str(data["gender"]) if "gender" in data else "neutral"
    return AmassTake(str(path), poses, trans, np.asarray(data["betas"], np.float64).ravel(), gender,
                     float(data["mocap_framerate"]))  # fmt: skip


def amass_canonical(
    take: AmassTake,
    model: BodyModel,
    target_fps: float | None = None,
    up_axis: str = "+z",
    forward_axis: str = "+x",
) -> tuple[np.ndarray, np.ndarray, float]:
    """Canonical joints (F, 22, 3) m, global rotations (F, 22, 3, 3) in REP 103, and the fps.

    ``target_fps`` resamples the take (any rate: data.resample, local joint rotations by slerp
    and the root translation linearly, before the kinematics); None keeps the take's frames.
    """
    j = min(model.num_joints, take.poses.shape[1] // 3)
    if j < skeleton.NUM_JOINTS:
        raise DataError(f"{take.source}: poses have {j} joints, need at least 22")
    local_r = axis_angle_to_matrix(take.poses[:, : 3 * j].reshape(-1, j, 3))
    trans, fps = take.trans, take.fps
    if target_fps is not None:
        r = resample.uniform(len(trans), take.fps, target_fps)
        local_r, trans, fps = r.rotations(local_r), r.linear(trans), float(target_fps)
    rest = model.rest_joints(take.betas)[:j]
    parents = model.parents[:j]
    local_t = np.empty((len(trans), j, 3))
    local_t[:, 0] = rest[0] + trans
    local_t[:, 1:] = rest[1:] - rest[parents[1:]]
    pos, rot = forward_kinematics(parents, local_t, local_r)
    pos, rot = pos[:, : skeleton.NUM_JOINTS], rot[:, : skeleton.NUM_JOINTS]
    c = frame_change(up_axis, forward_axis)
    pos = np.einsum("ab,fjb->fja", c, pos)
    rot = np.einsum("ab,fjbc,dc->fjad", c, rot, c)
    return pos, rot, fps
