"""Joint mapping files (config/skeletons/*.yaml) and the one conversion from a source rig to the
canonical skeleton in REP 103 (metres, x forward, y left, z up).

Conversion, for the source-world -> REP 103 rotation C (from ``up_axis`` / ``forward_axis``) and
the unit scale s:

    p_rep103 = s * C @ p_source
    R_rep103 = C @ R_source @ C.T

so a joint frame keeps its meaning relative to the body: the joint-local axes are renamed the same
way as the world axes. A joint whose source rotation is the identity has the identity here too.

Frame rate: ``canonical_from_bvh(..., fps=30)`` resamples the local pose (translations linearly,
rotations by slerp; :mod:`dsposer_ros.data.resample`) before the kinematics, so bones keep their
lengths at any source rate.

Units: a wrong ``unit_scale`` is refused (DataError naming ``unit_scale``, the measured height and
the value that fixes it) when the standing head is outside STANDING_HEAD_M above the feet: the
95th percentile over frames of the head joint's height above the lowest ankle / foot joint. The
band is wider than a head's real range so that short actors and stooped takes pass (Bandai's head
joint sits at the top of the neck: 1.19-1.40 m per take), yet every unit mix-up (a factor of at
least 2.54, inch vs cm) lands outside it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, Literal

import numpy as np
import yaml

from dsposer_ros import skeleton
from dsposer_ros.data import resample
from dsposer_ros.data.bvh import BvhMotion, forward_kinematics, local_transforms
from dsposer_ros.errors import DataError, DsposerError
from dsposer_ros.geometry import frame_change
from dsposer_ros.resources import find_resource

STANDING_HEAD_M: Final = (1.0, 2.2)  # accepted standing head-joint height above the feet, m
TYPICAL_HEAD_M: Final = 1.5  # what a suggested unit_scale aims at
# Length units met in motion files, metres per unit (CMU's ASF/BVH unit is 1/0.45 inch).
KNOWN_UNITS_M: Final = {
    "metres": 1.0,
    "decimetres": 0.1,
    "centimetres": 0.01,
    "millimetres": 0.001,
    "inches": 0.0254,
    "feet": 0.3048,
    "CMU units, 1/0.45 inch": 0.0254 / 0.45,
}
_FEET: Final = tuple(
    skeleton.JOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")
)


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
    motion: BvhMotion,
    mapping: SkeletonMapping,
    fps: float | None = None,
    check_units: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Canonical global joint positions (F, 22, 3) in metres and rotations (F, 22, 3, 3), REP 103,
    at ``fps`` (frame k at k / fps; None: the file's own frames).

    DataError (with the file name) when the mapping names a joint the file does not have, and
    (``check_units``) when the standing head height says ``unit_scale`` or ``up_axis`` is wrong.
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
    if fps is not None:
        r = resample.uniform(motion.num_frames, motion.fps, fps)
        trans, rots = r.linear(trans), r.rotations(rots)
    if mapping.bone_lengths_m:
        trans = _normalise_bones(motion, trans, mapping)
    pos, rot = forward_kinematics(motion.parents, trans, rots)
    out_p, out_r = _to_canonical(pos, rot, motion.names, mapping)
    if check_units:
        check_standing_height(out_p, mapping, motion.source)
    return out_p, out_r


def standing_head_height(joints: np.ndarray) -> float:
    """The head joint's height above the feet when standing, m: the 95th percentile over frames
    of head z minus the lowest ankle / foot joint z, canonical joints (F, 22, 3), z up."""
    j = np.asarray(joints, dtype=np.float64)
    above = j[:, skeleton.HEAD, 2] - j[:, list(_FEET), 2].min(axis=-1)
    return float(np.percentile(above, 95))


def suggest_unit_scale(height_m: float, unit_scale: float) -> tuple[float, str]:
    """The unit_scale (and its unit's name) that puts a head measured at ``height_m`` with
    ``unit_scale`` nearest to TYPICAL_HEAD_M: a known unit if one fits STANDING_HEAD_M."""
    raw = height_m / unit_scale  # the height in the file's own units
    lo, hi = STANDING_HEAD_M
    fits = [(n, s) for n, s in KNOWN_UNITS_M.items() if lo <= raw * s <= hi]
    if fits:
        name, scale = min(fits, key=lambda f: abs(np.log(raw * f[1] / TYPICAL_HEAD_M)))
        return scale, name
    return float(f"{TYPICAL_HEAD_M / raw:.3g}"), "no common unit fits"


def check_standing_height(joints: np.ndarray, mapping: SkeletonMapping, source: str) -> None:
    """DataError when canonical joints (F, 22, 3) m put a standing head outside STANDING_HEAD_M
    above the feet (or below the pelvis): the mapping's unit_scale (or up_axis) is wrong."""
    j = np.asarray(joints, dtype=np.float64)
    if j.shape[0] == 0:
        return
    where = mapping.path or mapping.name
    if np.median(j[:, skeleton.HEAD, 2] - j[:, skeleton.PELVIS, 2]) <= 0:
        raise DataError(
            f"{source}: the head is below the pelvis in most frames: up_axis "
            f"{mapping.up_axis!r} in {where} is not the rig's up axis"
        )
    h = standing_head_height(j)
    lo, hi = STANDING_HEAD_M
    if lo <= h <= hi:
        return
    scale, unit = suggest_unit_scale(h, mapping.unit_scale)
    raise DataError(
        f"{source}: the standing head is {h:.3g} m above the feet with unit_scale "
        f"{mapping.unit_scale:g} (a person: {lo:.1f}-{hi:.1f} m): set unit_scale to {scale:g} "
        f"({unit}) in {where}"
    )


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
