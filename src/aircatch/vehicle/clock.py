"""Mission clocks for real-time runs: seconds since start, optionally scaled (a simulator running
faster than real time) or stepped by hand (a dry run over a video file, tests)."""

from __future__ import annotations

import time


class ScaledClock:
    """Monotonic wall clock since construction, times ``scale``.  ``sleep(dt)`` waits ``dt``
    mission seconds."""

    def __init__(self, scale: float = 1.0) -> None:
        if not scale > 0:
            raise ValueError(f"clock scale must be positive, got {scale}")
        self.scale = float(scale)
        self._t0 = time.monotonic()

    def __call__(self) -> float:
        return (time.monotonic() - self._t0) * self.scale

    def sleep(self, dt: float) -> None:
        if dt > 0:
            time.sleep(dt / self.scale)

    def wall(self, dt: float) -> float:
        """Wall seconds of ``dt`` mission seconds."""
        return dt / self.scale


class ManualClock:
    """A clock that moves only when told (``advance``); ``sleep`` advances it."""

    scale = 1.0

    def __init__(self, t0: float = 0.0) -> None:
        self.t = float(t0)

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt

    def sleep(self, dt: float) -> None:
        if dt > 0:
            self.t += dt

    def wall(self, dt: float) -> float:
        return 0.0
