"""On-the-fly training windows agree with the numpy body vectors of the same windows."""

from __future__ import annotations

import numpy as np
import torch

from dsposer_ros.data.body_repr import encode_body
from dsposer_ros.training.body_data import batch_windows, from_arrays, synthetic_takes


def test_batch_windows_matches_encode_body() -> None:
    takes = synthetic_takes(3, 60, seed=5)
    data = from_arrays(takes, window=40)
    assert data.num_windows == 3 * 21
    starts = torch.tensor([0, 7, 60 + 15, 2 * 60 + 20])
    body, offsets = batch_windows(data, starts)
    for b, s in enumerate(starts.tolist()):
        k, first = s // 60, s % 60
        _, joints, rot6d, head = takes[k]
        sl = slice(first, first + 40)
        ref = encode_body(joints[sl], rot6d[sl], head[sl])
        np.testing.assert_allclose(body[b].numpy(), ref.body, atol=1e-5)
        np.testing.assert_allclose(offsets[b].numpy(), ref.offsets_m, atol=1e-5)
