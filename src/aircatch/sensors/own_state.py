"""Own-state measurement: the vehicle's state as its autopilot's estimator reports it.

A measurement function of the true state and a seeded generator; the noise levels come from the
scenario (zero by default: ArduCopter's EKF with RTK-grade GNSS is far better than what the
guidance needs).
"""

from __future__ import annotations

import math

import numpy as np

from aircatch.config.models import SensorNoiseConfig
from aircatch.messages import VehicleState


class OwnStateSensor:
    def __init__(self, cfg: SensorNoiseConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self._sigma = np.repeat([cfg.position_m, cfg.velocity_mps, cfg.attitude_rad, cfg.rate_rad_s], 3)
        self._noisy = bool(np.any(self._sigma > 0))

    def measure(self, p, v, q, omega) -> tuple[tuple, tuple, tuple, tuple]:
        """Noisy (p, v, q, omega) as float tuples; ``q`` is perturbed by a small rotation."""
        if not self._noisy:
            return p, v, q, omega
        n = self.rng.normal(size=12) * self._sigma
        p = (p[0] + n[0], p[1] + n[1], p[2] + n[2])
        v = (v[0] + n[3], v[1] + n[4], v[2] + n[5])
        # q * exp(delta/2), first order.
        w, x, y, z = q
        a, b, c = 0.5 * n[6], 0.5 * n[7], 0.5 * n[8]
        q = (w - x * a - y * b - z * c, x + w * a + y * c - z * b, y + w * b + z * a - x * c,
             z + w * c + x * b - y * a)
        s = math.sqrt(sum(e * e for e in q))
        q = tuple(e / s for e in q)
        omega = (omega[0] + n[9], omega[1] + n[10], omega[2] + n[11])
        return p, v, q, omega


def to_vehicle_state(t: float, p, v, q, omega, armed: bool) -> VehicleState:
    return VehicleState(t=t, p_W=np.array(p), v_W=np.array(v), q_WB=np.array(q),
                        omega_B=np.array(omega), armed=armed)
