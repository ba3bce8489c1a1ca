"""The head-only hand regressor in onnxruntime + numpy: an evaluation baseline, and the second
estimate of the imputer's head-regressor blend (inference.head_regressor_blend).

reg = HeadOnlyRegressor.from_directory("models/hand_head_regressor")
positions = reg.predict(head)  # head (B, T, 18) -> wrist positions (B, T, 2, 3), world, m
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dsposer_ros.errors import ModelError
from dsposer_ros.inference.hand_window import (
    CanonicalisationConfig,
    Normalisation,
    decanonicalise_hands,
    prepare_model_inputs,
)
from dsposer_ros.inference.providers import create_session

ONNX_NAME = "head_regressor.onnx"
JSON_NAME = "head_regressor.json"


class HeadOnlyRegressor:
    def __init__(self, onnx_path: Path, meta: dict, threads: int = 2, provider: str = "cpu",
                 on_note: Callable[[str], None] | None = None) -> None:
        try:
            self.window = int(meta["window"])
            self.norm = Normalisation.from_dict(meta["normalisation"])
            self.canon = CanonicalisationConfig(**meta["canonicalisation"])
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"{onnx_path.parent}: bad metadata ({err})") from err
        # it runs beside the imputer in the live node: workers sleep between windows
        self.session = create_session(onnx_path, threads, provider, on_note, spinning=False)

    @classmethod
    def from_directory(cls, path: str | Path, threads: int = 2, provider: str = "cpu",
                       on_note: Callable[[str], None] | None = None) -> HeadOnlyRegressor:
        path = Path(path)
        if not (path / ONNX_NAME).is_file() or not (path / JSON_NAME).is_file():
            raise ModelError(f"{path}: missing {ONNX_NAME} or {JSON_NAME}")
        try:
            meta = json.loads((path / JSON_NAME).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ModelError(f"{path / JSON_NAME}: cannot read metadata ({err})") from err
        return cls(path / ONNX_NAME, meta, threads, provider, on_note)

    def predict(self, head: np.ndarray, batch: int = 1024) -> np.ndarray:
        """head (B, T, 18) world-frame features -> wrist positions (B, T, 2, 3), world frame."""
        head = np.asarray(head, np.float64)
        if head.ndim != 3 or head.shape[1] != self.window:
            raise ModelError(f"head must be (B, {self.window}, 18), got {head.shape}")
        out = []
        dummy_vis = np.ones((*head.shape[:2], 2), bool)
        dummy_hands = np.zeros((*head.shape[:2], 2, 3))
        for i in range(0, head.shape[0], batch):
            sl = slice(i, i + batch)
            head_n, _, frame = prepare_model_inputs(
                head[sl], dummy_hands[sl], dummy_vis[sl], self.norm, self.canon
            )
            (pred,) = self.session.run(None, {"head": head_n})
            out.append(decanonicalise_hands(pred * self.norm.hand_std + self.norm.hand_mean, frame))
        return np.concatenate(out) if out else np.zeros((0, self.window, 2, 3))
