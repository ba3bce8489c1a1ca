"""A generator backend for the stream's unit tests: a fixed pose, with a different elbow bend per
window (so consecutive windows disagree at their border, as real generators do)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.geometry import axis_angle_to_matrix, matrix_to_rot6d
from dsposer_ros.inference.body_generator import GeneratedBodies, assemble_bodies
from dsposer_ros.inference.imputer import ImputedHands

OFFSETS_M = np.zeros((skeleton.NUM_JOINTS, 3))
OFFSETS_M[1:, 2] = -0.1  # every bone 10 cm "down" its parent
OFFSETS_M[skeleton.HEAD, 2] = 0.1
for _j in (3, 6, 9, 12):
    OFFSETS_M[_j, 2] = 0.12


class StandInGenerator:
    kind = "stand_in"
    meta: ClassVar[dict] = {}

    def __init__(self, window: int = 40, bend_per_window_rad: float = 0.2) -> None:
        self.window = window
        self.bend = bend_per_window_rad
        self.calls: list[tuple[Any, int, tuple[int, ...]]] = []

    def generate(
        self,
        head: np.ndarray,
        imputed: ImputedHands,
        offsets_m: np.ndarray,
        rng: np.random.Generator | None = None,
        context: Any = None,
        shift: int = 0,
        newest: int | None = None,
    ) -> GeneratedBodies:
        self.calls.append((context, shift, head.shape))
        b, t = head.shape[:2]
        local = np.broadcast_to(np.eye(3), (b, t, skeleton.NUM_JOINTS, 3, 3)).copy()
        angle = self.bend * len(self.calls)
        local[..., skeleton.JOINT_INDEX["left_elbow"], :, :] = axis_angle_to_matrix(
            np.array([0.0, angle, 0.0])
        )
        body = matrix_to_rot6d(local).reshape(b, t, -1)
        return assemble_bodies(body[None], offsets_m, head, len(self.calls), newest)
