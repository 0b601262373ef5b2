"""Downward lidar (LightWare LW20/C): range along body -z, 1 cm resolution, 0.2-100 m."""

from __future__ import annotations

import math

import numpy as np

from aircatch.config.models import SensorNoiseConfig


class Lidar:
    def __init__(self, cfg: SensorNoiseConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng

    def measure(self, true_range_m: float) -> float:
        """Reported range (m): noisy, quantised to 1 cm; inf outside the sensor's range."""
        c = self.cfg
        if not math.isfinite(true_range_m) or true_range_m > c.lidar_max_m:
            return math.inf
        r = true_range_m + (self.rng.normal() * c.lidar_m if c.lidar_m > 0 else 0.0)
        return round(max(r, c.lidar_min_m), 2)
