"""Which visual target the guidance follows: the drone at long range, the ball when close (the
paper, section 2.2: "when the distance between the target UAV and own UAV is within a certain
limit, the target tracking switches to the red ball"), with hysteresis so it does not chatter."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class VisualTarget(enum.Enum):
    NONE = "none"
    DRONE = "drone"
    BALL = "ball"


@dataclass
class TargetSwitch:
    """Switch to the ball below ``near_m`` (when the ball is tracked), back to the drone only
    beyond ``far_m`` or when the ball track is gone."""

    near_m: float = 12.0
    far_m: float = 16.0
    current: VisualTarget = VisualTarget.NONE

    def __post_init__(self) -> None:
        if not self.far_m > self.near_m > 0:
            raise ValueError(f"target switch needs far_m > near_m > 0, got {self.far_m}, {self.near_m}")

    def update(self, ball_range_m: float | None, drone_range_m: float | None) -> VisualTarget:
        """Ranges are None when that target is not tracked."""
        if ball_range_m is None:
            self.current = VisualTarget.NONE if drone_range_m is None else VisualTarget.DRONE
        elif drone_range_m is None:
            self.current = VisualTarget.BALL
        elif self.current == VisualTarget.BALL:
            if ball_range_m > self.far_m:
                self.current = VisualTarget.DRONE
        else:
            self.current = VisualTarget.BALL if ball_range_m < self.near_m else VisualTarget.DRONE
        return self.current
