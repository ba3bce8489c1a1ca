"""At most N stamps a second, one per 1/N s slot of the stamps' own time line (no rclpy).

For streams faster than a node needs (a 250 Hz tracker, a 1 kHz trajectory): a stamp in the same
slot as the last one taken is left out. Slots, not a minimum gap, so that a stream just above N
keeps close to N a second instead of every second stamp; a stream below N loses none as long as
two of its stamps never share a slot (its period is over 1/N). Stamps in ns.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class RateSlots:
    max_rate_hz: float = 0.0  # 0: every stamp is taken
    _last_ns: int | None = field(default=None, init=False)

    def take(self, stamp_ns: int) -> bool:
        """Whether this stamp is taken (and then remembered); a stamp before the last one taken
        starts a new time line (a bag loop, a clock reset) and is taken."""
        if self.max_rate_hz > 0 and self._last_ns is not None and stamp_ns >= self._last_ns:
            slot_ns = 1e9 / self.max_rate_hz
            if stamp_ns // slot_ns == self._last_ns // slot_ns:
                return False
        self._last_ns = stamp_ns
        return True

    def reset(self) -> None:
        self._last_ns = None
