"""Head poses at any rate -> one pose per model frame, by nearest-stamp resampling.

The model runs at a fixed frame rate (30 fps); headsets and recordings give the head pose at 30 Hz
to 1 kHz, with jitter, and sometimes at a rate a little off the nominal (29.97 Hz). The resampler
lays a grid `period_ns` apart over the head stream and picks, for each grid point, the sample
whose stamp is nearest to it; the frame keeps that sample's own stamp, so hands and outputs refer
to a pose that was really measured. A sample is chosen once the next sample has shown which of
the two is nearer (one-sample look-ahead), or at once where the source's own spacing says no later
sample can be nearer. A sample less than half a period after the last frame is never a frame (a
hole in the stream gives one longer step, not two close frames).

The grid is phase-locked to the source with a small gain: it follows a source that runs slightly
fast or slow instead of slipping a frame every few hundred, while the choice stays the nearest
sample to within a fraction of the source's period. A source at or below the model rate gives
every sample (the grid restarts from a sample that came later than half a period past it).
Only stamps decide: the result does not depend on when the samples arrive. No rclpy here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class HeadSample(NamedTuple):
    stamp_ns: int
    position: np.ndarray  # (3,) metres, world
    quat_xyzw: np.ndarray  # (4,) unit quaternion


@dataclass
class HeadResampler:
    period_ns: int
    phase_gain: float = 0.05  # share of each choice's offset from its grid point the grid follows
    _target_ns: int | None = field(default=None, init=False)  # the next grid point
    _candidate: HeadSample | None = field(default=None, init=False)  # newest sample before it
    _last_stamp_ns: int | None = field(default=None, init=False)
    _last_chosen_ns: int | None = field(default=None, init=False)
    skipped: int = field(default=0, init=False)  # samples that became no frame (decimated)

    def reset(self) -> None:
        """Start again (a gap or a jump back). A sample still waiting for its successor goes: it
        was more than half the source's spacing short of its grid point."""
        self._target_ns = None
        if self._candidate is not None:
            self.skipped += 1
        self._candidate = None
        self._last_stamp_ns = self._last_chosen_ns = None

    def add(self, sample: HeadSample) -> list[HeadSample]:
        """Feed one sample (stamps increasing); -> the samples chosen as frames, in order."""
        chosen: list[HeadSample] = []
        spacing = None if self._last_stamp_ns is None else sample.stamp_ns - self._last_stamp_ns
        self._last_stamp_ns = sample.stamp_ns
        if self._last_chosen_ns is not None:
            if sample.stamp_ns - self._last_chosen_ns < self.period_ns // 2:
                self.skipped += 1
                return chosen  # too close to the last frame to be the next one
        if self._target_ns is None:
            self._choose(sample, chosen)
            return chosen
        if self._candidate is not None and sample.stamp_ns >= self._target_ns:
            # The grid point lies between the candidate and this sample: the nearer one wins
            # (the earlier one on a tie).
            if self._target_ns - self._candidate.stamp_ns <= sample.stamp_ns - self._target_ns:
                self._choose(self._candidate, chosen)
            else:
                self.skipped += 1
            self._candidate = None
        if sample.stamp_ns >= self._target_ns:
            self._choose(sample, chosen)
        elif spacing is not None and 2 * (self._target_ns - sample.stamp_ns) <= spacing:
            # The next sample, if the source keeps its spacing, lands farther from the grid point.
            if self._candidate is not None:
                self.skipped += 1  # this one is nearer than the waiting one
            self._choose(sample, chosen)
        else:
            if self._candidate is not None:
                self.skipped += 1  # a newer sample before the grid point replaces it
            self._candidate = sample
        return chosen

    def _choose(self, sample: HeadSample, chosen: list[HeadSample]) -> None:
        chosen.append(sample)
        self._candidate = None
        stamp = self._last_chosen_ns = sample.stamp_ns
        if self._target_ns is None:
            self._target_ns = stamp + self.period_ns
            return
        offset = stamp - self._target_ns
        self._target_ns += self.period_ns + round(self.phase_gain * offset)
        if self._target_ns - stamp < self.period_ns // 2:
            # A source at or below the model rate, or a hole in it: start the grid again here.
            self._target_ns = stamp + self.period_ns
