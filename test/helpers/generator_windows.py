"""A generator_data-like .npz of synthetic windows (body-generator training and benchmark tests):
head and hands from training.synthetic, imputed hands = truth + noise, random codes and bodies."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsposer_ros.training.synthetic import make_windows

K = 512  # the committed VQ-VAE's codebook


def write_windows(path: Path, n: int, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    w = make_windows(n, 40, 9, seed=seed)
    noise = rng.normal(0, 0.02, w.hands.shape).astype(np.float32)
    var = rng.uniform(1e-4, 1e-2, w.hands.shape).astype(np.float32)
    np.savez(
        path,
        head=w.head,
        hands_gt=w.hands,
        visible=w.visible,
        mean=w.hands + noise,
        aleatoric=var,
        epistemic=0.5 * var,
        codes=rng.integers(0, K, (n, 40)).astype(np.int16),
        joints=rng.normal(0, 0.3, (n, 40, 22, 3)).astype(np.float16),
        offsets=np.tile(rng.normal(0, 0.1, (1, 22, 3)), (n, 1, 1)).astype(np.float32),
        take=np.array([f"synthetic_{i}" for i in range(n)]),
    )
    return path
