"""Joint mapping files (config/skeletons/*.yaml) and the one conversion from a source rig to the
canonical skeleton in REP 103 (metres, x forward, y left, z up).

Conversion, for the source-world -> REP 103 rotation C (from ``up_axis`` / ``forward_axis``) and
the unit scale s:

    p_rep103 = s * C @ p_source
    R_rep103 = C @ R_source @ C.T

so a joint frame keeps its meaning relative to the body: the joint-local axes are renamed the same
way as the world axes. A joint whose source rotation is the identity has the identity here too.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import yaml

from dsposer_ros import skeleton
from dsposer_ros.data.bvh import BvhMotion, forward_kinematics, local_transforms
from dsposer_ros.errors import DataError, DsposerError
from dsposer_ros.geometry import frame_change
from dsposer_ros.resources import find_resource


def config_dir() -> Path:
    """config/skeletons of the checkout or the installed share directory."""
    try:
        return find_resource("config/skeletons")
    except DsposerError:
        return Path(__file__).resolve().parents[2] / "config" / "skeletons"


@dataclass(frozen=True)
class DerivedJoint:
    """A canonical joint the rig lacks: on the segment a -> b at ``t``, rotation of ``rotation``."""

    between: tuple[str, str]
    t: float
    rotation: str


@dataclass(frozen=True)
class SkeletonMapping:
    """A parsed mapping file. ``joints`` maps source joint name -> canonical joint name."""

    name: str
    joints: dict[str, str]
    derived: dict[str, DerivedJoint]
    unit_scale: float
    up_axis: str
    forward_axis: str
    position_channels: Literal["replace", "add"] = "replace"
    head: str = ""
    left_wrist: str = ""
    right_wrist: str = ""
    bone_lengths_m: dict[str, float] = field(default_factory=dict)
    digest: str = ""  # sha256 of the file's bytes (cache key)
    path: str = ""

    @property
    def to_rep103(self) -> np.ndarray:
        """Rotation C from source-world coordinates to REP 103."""
        return frame_change(self.up_axis, self.forward_axis)

    def source_for(self, canonical: str) -> str | None:
        """Source joint mapped to a canonical joint, or None if it is derived/absent."""
        return next((s for s, c in self.joints.items() if c == canonical), None)


def mapping_path(name_or_path: str | Path) -> Path:
    """A mapping by short name ('bandai') from config/skeletons/, or a path to a yaml."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        return p
    return config_dir() / f"{name_or_path}.yaml"


def load_mapping(name_or_path: str | Path = "bandai") -> SkeletonMapping:
    """Load and validate a mapping file; DataError on anything inconsistent."""
    path = mapping_path(name_or_path)
    try:
        raw_bytes = path.read_bytes()
        raw = yaml.safe_load(raw_bytes)
    except (OSError, yaml.YAMLError) as err:
        raise DataError(f"{path}: cannot read skeleton mapping: {err}") from err
    if not isinstance(raw, dict) or "joints" not in raw:
        raise DataError(f"{path}: a skeleton mapping needs a 'joints' table")
    try:
        joints = {str(k): str(v) for k, v in raw["joints"].items()}
        derived = {
            str(k): DerivedJoint(
                between=(str(v["between"][0]), str(v["between"][1])),
                t=float(v.get("t", 0.5)),
                rotation=str(v.get("rotation", v["between"][0])),
            )
            for k, v in (raw.get("derived") or {}).items()
        }
        mapping = SkeletonMapping(
            name=str(raw.get("name", path.stem)),
            joints=joints,
            derived=derived,
            unit_scale=float(raw.get("unit_scale", 1.0)),
            up_axis=str(raw.get("up_axis", "+z")),
            forward_axis=str(raw.get("forward_axis", "+x")),
            position_channels=raw.get("position_channels", "replace"),
            head=str(raw.get("head", "")),
            left_wrist=str(raw.get("left_wrist", "")),
            right_wrist=str(raw.get("right_wrist", "")),
            bone_lengths_m={str(k): float(v) for k, v in (raw.get("bone_lengths_m") or {}).items()},
            digest=hashlib.sha256(raw_bytes).hexdigest(),
            path=str(path),
        )
        frame_change(mapping.up_axis, mapping.forward_axis)
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise DataError(f"{path}: malformed skeleton mapping: {err}") from err
    _validate(mapping, path)
    return mapping


def _validate(m: SkeletonMapping, path: Path) -> None:
    targets = list(m.joints.values()) + list(m.derived)
    unknown = sorted(set(targets) - set(skeleton.JOINT_NAMES))
    if unknown:
        raise DataError(f"{path}: unknown canonical joints {unknown}")
    dup = sorted({t for t in targets if targets.count(t) > 1})
    if dup:
        raise DataError(f"{path}: canonical joints mapped twice: {dup}")
    missing = sorted(set(skeleton.JOINT_NAMES) - set(targets))
    if missing:
        raise DataError(f"{path}: canonical joints not mapped or derived: {missing}")
    for role, canonical in (
        ("head", "head"),
        ("left_wrist", "left_wrist"),
        ("right_wrist", "right_wrist"),
    ):
        src = getattr(m, role)
        if src and m.joints.get(src) != canonical:
            raise DataError(f"{path}: {role}: {src!r} is not mapped to {canonical!r} in 'joints'")
    if m.position_channels not in ("replace", "add"):
        raise DataError(f"{path}: position_channels must be 'replace' or 'add'")
    if not m.unit_scale > 0:
        raise DataError(f"{path}: unit_scale must be positive")


def canonical_from_bvh(
    motion: BvhMotion, mapping: SkeletonMapping
) -> tuple[np.ndarray, np.ndarray]:
    """Canonical global joint positions (F, 22, 3) in metres and rotations (F, 22, 3, 3), REP 103.

    DataError (with the file name) when the mapping names a joint the file does not have.
    """
    needed = set(mapping.joints) | {
        j for d in mapping.derived.values() for j in (*d.between, d.rotation)
    }
    absent = sorted(needed - set(motion.names))
    if absent:
        raise DataError(
            f"{motion.source}: joints {absent} of mapping {mapping.name!r} are not in the file "
            f"(file has {', '.join(motion.names)})"
        )
    trans, rots = local_transforms(motion, mapping.position_channels)
    if mapping.bone_lengths_m:
        trans = _normalise_bones(motion, trans, mapping)
    pos, rot = forward_kinematics(motion.parents, trans, rots)
    return _to_canonical(pos, rot, motion.names, mapping)


def _normalise_bones(motion: BvhMotion, trans: np.ndarray, mapping: SkeletonMapping) -> np.ndarray:
    out = trans.copy()
    for joint, length_m in mapping.bone_lengths_m.items():
        k = motion.joint(joint)
        norm = np.linalg.norm(out[:, k], axis=-1, keepdims=True)
        out[:, k] *= (length_m / mapping.unit_scale) / np.maximum(norm, 1e-9)
    return out


def _to_canonical(
    pos: np.ndarray, rot: np.ndarray, names: tuple[str, ...], mapping: SkeletonMapping
) -> tuple[np.ndarray, np.ndarray]:
    f = pos.shape[0]
    out_p = np.empty((f, skeleton.NUM_JOINTS, 3))
    out_r = np.empty((f, skeleton.NUM_JOINTS, 3, 3))
    index = {n: i for i, n in enumerate(names)}
    for src, canonical in mapping.joints.items():
        k = skeleton.JOINT_INDEX[canonical]
        out_p[:, k] = pos[:, index[src]]
        out_r[:, k] = rot[:, index[src]]
    for canonical, d in mapping.derived.items():
        k = skeleton.JOINT_INDEX[canonical]
        a, b = pos[:, index[d.between[0]]], pos[:, index[d.between[1]]]
        out_p[:, k] = (1 - d.t) * a + d.t * b
        out_r[:, k] = rot[:, index[d.rotation]]
    c = mapping.to_rep103
    out_p = mapping.unit_scale * np.einsum("ab,fjb->fja", c, out_p)
    out_r = np.einsum("ab,fjbc,dc->fjad", c, out_r, c)
    return out_p, out_r
