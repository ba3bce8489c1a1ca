"""Body-regressor training windows (the generator_data keys train_regressor reads) from synthetic
motion, with the wrists as the 'imputed' hands and a small constant variance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.data.body_repr import encode_body
from dsposer_ros.training.body_data import synthetic_takes


def write_windows(path: Path, n: int = 6, seed: int = 0) -> dict[str, np.ndarray]:
    """Generator windows (the generator_data keys the trainer reads) from synthetic motion,
    with the wrists as the 'imputed' hands and a small constant variance."""
    takes = synthetic_takes(n, 40, seed=seed)
    joints = np.stack([t[1] for t in takes])
    rot6d = np.stack([t[2] for t in takes])
    head = np.stack([t[3] for t in takes])
    w = encode_body(joints, rot6d, head)
    wrists = list(skeleton.WRISTS)
    mean = np.concatenate([joints[:, :, wrists], rot6d[:, :, wrists]], axis=-1)
    data = {
        "head": head.astype(np.float32),
        "mean": mean.astype(np.float32),
        "aleatoric": np.full(mean.shape, 1e-3, np.float32),
        "epistemic": np.full(mean.shape, 1e-4, np.float32),
        "body": w.body.astype(np.float16),
        "offsets": w.offsets_m.astype(np.float32),
    }
    np.savez(path, **data)
    return data
