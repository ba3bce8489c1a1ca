"""Decimation of the head stream to the model's frame rate: nearest-stamp resampling."""

from __future__ import annotations

import numpy as np
import pytest

from dsposer_ros.inference.frame_sync import FrameAssembler
from dsposer_ros.inference.head_resampler import HeadResampler, HeadSample

MODEL_PERIOD = round(1e9 / 30)
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def resample(stamps: np.ndarray) -> np.ndarray:
    r = HeadResampler(MODEL_PERIOD)
    chosen = []
    for s in stamps:
        chosen += r.add(HeadSample(int(s), np.zeros(3), IDENTITY))
    return np.array([c.stamp_ns for c in chosen], dtype=np.int64)


def source(rate_hz: float, seconds: float, jitter_ns: int = 0, seed: int = 0) -> np.ndarray:
    n = int(seconds * rate_hz)
    stamps = np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64) + 1_700_000_000 * 10**9
    if jitter_ns:
        stamps += np.random.default_rng(seed).integers(-jitter_ns, jitter_ns + 1, n)
    return stamps


@pytest.mark.parametrize("rate_hz", [60, 90, 120, 200, 1000])
def test_frames_are_the_model_period_apart(rate_hz: int) -> None:
    stamps = source(rate_hz, 20.0)
    frames = resample(stamps)
    step = 1e9 / rate_hz
    spacing = np.diff(frames)
    # As close to the model's period as samples allow: within the source's period...
    assert np.abs(spacing - MODEL_PERIOD).max() <= step + 2
    # ... exactly on average, with no frame lost or added over 20 s.
    assert len(frames) == pytest.approx(20.0 * 30, abs=1)
    assert abs(spacing.mean() - MODEL_PERIOD) < 0.01 * step
    # Each frame is the sample nearest its point of the model's grid.
    grid = frames[0] + np.arange(len(frames)) * 1e9 / 30
    nearest = stamps[np.abs(stamps[None, :] - grid[:, None]).argmin(axis=1)]
    assert np.abs(frames - grid).max() <= step / 2 + 2
    assert (np.abs(frames - grid) <= np.abs(nearest - grid) + 2).all()


@pytest.mark.parametrize("rate_hz", [200, 1000])
def test_frame_assembler_decimates_to_the_model_rate(rate_hz: int) -> None:
    """The imputation node's path: heads at rate_hz, hands with every head pose."""
    a = FrameAssembler()
    frames, skipped = [], []
    for s in source(rate_hz, 5.0):
        events = a.add_head(int(s), np.zeros(3), IDENTITY)
        frames += events.frames
        skipped += events.skipped
        frames += a.add_hands(int(s), np.array([True, False]), np.ones((2, 3))).frames
    spacing = np.diff([f.stamp_ns for f in frames])
    assert len(frames) == pytest.approx(150, abs=1)
    assert np.abs(spacing - MODEL_PERIOD).max() <= 1e9 / rate_hz + 2
    assert all(f.visible[0] and not f.visible[1] for f in frames)
    # Every other head pose is reported as decimated (one may still wait as a candidate).
    assert 0 <= len(source(rate_hz, 5.0)) - len(frames) - len(skipped) <= 1


def test_jittery_source_still_gives_the_model_period() -> None:
    jitter = 1_000_000  # +-1 ms on a 200 Hz clock
    frames = resample(source(200, 20.0, jitter_ns=jitter))
    spacing = np.diff(frames)
    assert len(frames) == pytest.approx(600, abs=1)
    assert np.abs(spacing - MODEL_PERIOD).max() <= 5_000_000 + 2 * jitter
    assert abs(spacing.mean() - MODEL_PERIOD) < 50_000


@pytest.mark.parametrize("rate_hz", [29.97, 30.0, 30.03])
def test_a_source_at_about_the_model_rate_gives_every_sample(rate_hz: float) -> None:
    """A grid locked to the source: no frame lost (a 2-period step) or doubled over a minute."""
    stamps = source(rate_hz, 60.0, jitter_ns=2_000_000, seed=1)
    assert np.array_equal(resample(stamps), stamps)


def test_59_94_hz_gives_every_second_sample() -> None:
    stamps = source(59.94, 60.0)
    assert np.array_equal(resample(stamps), stamps[::2])


def test_slower_source_and_holes() -> None:
    slow = source(25, 4.0)
    assert np.array_equal(resample(slow), slow)  # below the model rate: every sample
    fast = source(200, 2.0)
    holey = np.concatenate([fast[:9], fast[20:]])  # 55 ms without a pose
    frames = resample(holey)
    assert np.diff(frames).min() >= MODEL_PERIOD // 2  # never two frames close together
    assert np.diff(frames).max() <= 2 * MODEL_PERIOD
