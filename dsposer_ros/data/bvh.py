"""BVH reader and forward kinematics, for any rig: joint names, offsets and channel orders are read
from the file.

``parse_bvh`` gives a :class:`BvhMotion` in the file's own units and axes; ``forward_kinematics``
gives global joint positions and rotations in those units and axes. Conversion to the canonical
skeleton and to REP 103 (metres, x forward, y left, z up) happens once, in
:mod:`dsposer_ros.data.mapping`, driven by a mapping file (config/skeletons/*.yaml).

Position channels (``Xposition`` ...) replace the matching OFFSET component of their joint by
default (MotionBuilder-style exports such as Bandai-Namco's, where every joint carries them);
``position_channels="add"`` adds them to the offset instead.

Malformed input raises :class:`dsposer_ros.errors.DataError` naming the file and the problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from dsposer_ros.errors import DataError
from dsposer_ros.geometry import euler_to_matrix

_POSITION_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROTATION_CHANNELS = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}


@dataclass(frozen=True)
class BvhMotion:
    """A parsed BVH file. Units and axes are the file's own.

    names: joint names (End Sites excluded), parents before children.
    parents: (J,) int, -1 for the root.
    offsets: (J, 3) OFFSET of each joint in its parent's frame.
    channels: per joint, the channel names in file order (e.g. ("Xposition", ..., "Yrotation")).
    channel_start: (J,) column of each joint's first channel in ``motion``.
    frame_time: seconds per frame.
    motion: (F, C) float64 channel values (rotations in degrees).
    """

    source: str
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_start: np.ndarray
    frame_time: float
    motion: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second; snapped to an integer within 1e-4 of it (files store 0.0333333 s, or
        0.008333 s for 120 fps: 120.005)."""
        fps = 1.0 / self.frame_time
        return float(round(fps)) if abs(fps - round(fps)) < 1e-4 * fps else fps

    def joint(self, name: str) -> int:
        """Index of a joint by name; DataError if the file has no such joint."""
        try:
            return self.names.index(name)
        except ValueError:
            msg = f"{self.source}: no joint named {name!r} in the BVH hierarchy"
            raise DataError(msg) from None


def read_bvh(path: str | Path) -> BvhMotion:
    """Read and parse a .bvh file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise DataError(f"{path}: cannot read BVH file: {err}") from err
    return parse_bvh(text, source=str(path))


def parse_bvh(text: str, source: str = "<bvh>") -> BvhMotion:
    """Parse BVH text. ``source`` names the file in error messages."""
    head, sep, body = text.partition("MOTION")
    if not sep:
        raise DataError(f"{source}: no MOTION section (truncated or not a BVH file)")
    names, parents, offsets, channels = _parse_hierarchy(head, source)
    num_channels = sum(len(c) for c in channels)
    starts = np.cumsum([0] + [len(c) for c in channels[:-1]]).astype(np.int64)
    frames, frame_time, rows = _parse_motion_header(body, source)
    motion = _parse_rows(rows, frames, num_channels, source)
    _check_finite(motion, names, channels, source)
    return BvhMotion(
        source=source,
        names=tuple(names),
        parents=np.asarray(parents, dtype=np.int64),
        offsets=np.asarray(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(tuple(c) for c in channels),
        channel_start=starts,
        frame_time=frame_time,
        motion=motion,
    )


def _parse_hierarchy(
    head: str, source: str
) -> tuple[list[str], list[int], list[list[float]], list[list[str]]]:
    tokens = head.split()
    if not tokens or tokens[0] != "HIERARCHY":
        raise DataError(f"{source}: file does not start with HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []  # joint index per open brace; -2 marks an End Site
    pending: int | None = None
    i = 1
    try:
        while i < len(tokens):
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                parent = next((s for s in reversed(stack) if s >= 0), -1)
                if tok == "JOINT" and parent < 0:
                    raise DataError(f"{source}: JOINT {tokens[i + 1]!r} outside any ROOT")
                names.append(tokens[i + 1])
                parents.append(parent)
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                pending = len(names) - 1
                i += 2
            elif tok == "End":
                pending = -2
                i += 2  # "End Site"
            elif tok == "{":
                if pending is None:
                    raise DataError(f"{source}: unexpected '{{' in HIERARCHY")
                stack.append(pending)
                pending = None
                i += 1
            elif tok == "}":
                if not stack:
                    raise DataError(f"{source}: unbalanced '}}' in HIERARCHY")
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                values = [float(v) for v in tokens[i + 1 : i + 4]]
                if len(values) != 3:
                    raise DataError(f"{source}: OFFSET with fewer than 3 values")
                if stack and stack[-1] >= 0:
                    offsets[stack[-1]] = values
                i += 4
            elif tok == "CHANNELS":
                n = int(tokens[i + 1])
                chans = tokens[i + 2 : i + 2 + n]
                if len(chans) != n or not stack or stack[-1] < 0:
                    raise DataError(f"{source}: bad CHANNELS line")
                for c in chans:
                    if c.lower() not in _POSITION_CHANNELS and c.lower() not in _ROTATION_CHANNELS:
                        raise DataError(f"{source}: unknown channel {c!r}")
                channels[stack[-1]] = chans
                i += 2 + n
            else:
                raise DataError(f"{source}: unexpected token {tok!r} in HIERARCHY")
    except (ValueError, IndexError) as err:
        raise DataError(f"{source}: malformed HIERARCHY: {err}") from err
    if stack:
        raise DataError(f"{source}: HIERARCHY is not closed (truncated file?)")
    if not names:
        raise DataError(f"{source}: HIERARCHY has no joints")
    return names, parents, offsets, channels


def _parse_motion_header(body: str, source: str) -> tuple[int, float, list[str]]:
    lines = body.split("\n")
    frames: int | None = None
    frame_time: float | None = None
    k = 0
    try:
        while k < len(lines) and (frames is None or frame_time is None):
            line = lines[k].strip()
            k += 1
            if not line:
                continue
            if line.startswith("Frames:"):
                frames = int(line.split(":", 1)[1])
            elif line.startswith("Frame Time:"):
                frame_time = float(line.split(":", 1)[1])
            else:
                raise DataError(f"{source}: unexpected line {line[:40]!r} in the MOTION header")
    except ValueError as err:
        raise DataError(f"{source}: bad MOTION header: {err}") from err
    if frames is None or frame_time is None:
        raise DataError(f"{source}: MOTION section lacks 'Frames:' or 'Frame Time:' (truncated?)")
    if frames < 0 or not (frame_time > 0 and math.isfinite(frame_time)):
        raise DataError(f"{source}: bad Frames ({frames}) or Frame Time ({frame_time})")
    rows = [ln for ln in lines[k:] if ln.strip()]
    return frames, frame_time, rows


def _parse_rows(rows: list[str], frames: int, num_channels: int, source: str) -> np.ndarray:
    if len(rows) < frames:
        raise DataError(
            f"{source}: header says Frames: {frames} but the file has {len(rows)} rows "
            "(missing frames or truncated file)"
        )
    if len(rows) > frames:
        raise DataError(f"{source}: header says Frames: {frames} but the file has {len(rows)} rows")
    try:
        flat = np.array(" ".join(rows).split(), dtype=np.float64)
    except ValueError as err:
        raise DataError(f"{source}: non-numeric value in MOTION data: {err}") from err
    if flat.size != frames * num_channels:
        for r, row in enumerate(rows):
            n = len(row.split())
            if n != num_channels:
                raise DataError(
                    f"{source}: frame {r} has {n} values, expected {num_channels} "
                    "(truncated file or wrong CHANNELS)"
                )
    return flat.reshape(frames, num_channels)


def _check_finite(
    motion: np.ndarray, names: list[str], channels: list[list[str]], source: str
) -> None:
    bad = ~np.isfinite(motion)
    if bad.any():
        frame, col = (int(v) for v in np.argwhere(bad)[0])
        labels = [f"{n}.{c}" for n, cs in zip(names, channels, strict=True) for c in cs]
        raise DataError(
            f"{source}: {int(bad.sum())} non-finite values (NaN/inf) in MOTION, first at frame "
            f"{frame}, channel {labels[col]}"
        )


def local_transforms(
    motion: BvhMotion,
    position_channels: Literal["replace", "add"] = "replace",
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame local translations (F, J, 3) and rotations (F, J, 3, 3) of every joint."""
    f, j = motion.num_frames, len(motion.names)
    trans = np.broadcast_to(motion.offsets, (f, j, 3)).copy()
    rots = np.broadcast_to(np.eye(3), (f, j, 3, 3)).copy()
    for k, chans in enumerate(motion.channels):
        start = int(motion.channel_start[k])
        order = ""
        rot_cols: list[int] = []
        for c_i, c in enumerate(chans):
            low = c.lower()
            if low in _POSITION_CHANNELS:
                axis = _POSITION_CHANNELS[low]
                values = motion.motion[:, start + c_i]
                if position_channels == "add":
                    trans[:, k, axis] += values
                else:
                    trans[:, k, axis] = values
            else:
                order += _ROTATION_CHANNELS[low]
                rot_cols.append(start + c_i)
        if order:
            rots[:, k] = euler_to_matrix(motion.motion[:, rot_cols], order, degrees=True)
    return trans, rots


def forward_kinematics(
    parents: np.ndarray, local_trans: np.ndarray, local_rots: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Global positions (F, J, 3) and rotations (F, J, 3, 3) from local transforms.

    ``parents`` must list each parent before its children (BVH and SMPL order do).
    """
    f, j = local_trans.shape[:2]
    pos = np.empty((f, j, 3))
    rot = np.empty((f, j, 3, 3))
    for k in range(j):
        p = int(parents[k])
        if p < 0:
            pos[:, k] = local_trans[:, k]
            rot[:, k] = local_rots[:, k]
        else:
            rot[:, k] = rot[:, p] @ local_rots[:, k]
            pos[:, k] = pos[:, p] + np.einsum("fab,fb->fa", rot[:, p], local_trans[:, k])
    return pos, rot


def bvh_global_transforms(
    motion: BvhMotion, position_channels: Literal["replace", "add"] = "replace"
) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions (F, J, 3) and rotations (F, J, 3, 3), file units and axes."""
    trans, rots = local_transforms(motion, position_channels)
    return forward_kinematics(motion.parents, trans, rots)
