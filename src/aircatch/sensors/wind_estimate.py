"""The autopilot's wind estimate, as ArduPilot's EKF3 makes it on a multirotor from drag.

ArduPilot estimates the wind without an airspeed sensor once its drag model is set up
("Windspeed Estimation and Baro Compensation", https://ardupilot.org/copter/docs/airspeed-estimation.html:
EK3_DRAG_BCOEF_X/Y from the vehicle's mass and areas, EK3_DRAG_MCOEF from a test flight): the
accelerometers' specific force across the thrust axis is the air's drag, the drag model turns it
into the velocity of the air relative to the body, and the estimated ground velocity less that is
the wind (NavEKF3_core::FuseDragForces).  It reaches the ground station and companion computers as
MAVLink WIND.

Emulated here from the world's truth the way the estimator would err:

* the drag, measured in the body frame, is rotated into the world with the *estimated* attitude
  and added to the *estimated* velocity, so the own-state errors enter as they would;
* the drag coefficients are fitted from photographs and one flight, so the air velocity carries a
  scale error, drawn per trial;
* the EKF's wind states move slowly (their process noise, EK3_WIND_P_NSE), so the estimate follows
  the air over ``response_s`` and averages out turbulence; it starts from calm at take-off, as the
  EKF's wind states do.

The estimate is horizontal: the drag along the thrust axis is not separable from thrust.
"""

from __future__ import annotations

import math

import numpy as np

from aircatch.config.models import WindEstimateConfig


class WindEstimator:
    """The wind as the autopilot reports it (m/s, world ENU, the way the air moves), once per
    control period ``dt_s``.  ``rng`` draws the drag model's scale error, once."""

    def __init__(self, cfg: WindEstimateConfig, dt_s: float, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._alpha = -math.expm1(-dt_s / cfg.response_s)
        self._scale = 1.0 + (cfg.drag_scale_sigma * float(rng.normal()) if cfg.drag_scale_sigma > 0 else 0.0)
        self._wx = self._wy = 0.0
        self._airborne = False

    def update(self, airborne: bool, v_true, air_W, R_true, R_est, v_est) -> None:
        """Advance one period.  ``v_true``: the body's true velocity, ``air_W``: the air's
        velocity where it flies (mean, turbulence, gusts), ``R_true``/``R_est``: its true and
        estimated attitude (R_WB row-major, 9 floats), ``v_est``: its estimated velocity."""
        if not airborne:
            # On the ground the drag fusion is off and the states are reset for the next flight.
            self._airborne = False
            self._wx = self._wy = 0.0
            return
        self._airborne = True
        # Plain floats: this runs every control tick for every UAV, where numpy's per-call cost
        # would exceed the arithmetic.
        ax, ay, az = v_true[0] - air_W[0], v_true[1] - air_W[1], v_true[2] - air_W[2]
        R = R_true
        bx = R[0] * ax + R[3] * ay + R[6] * az
        by = R[1] * ax + R[4] * ay + R[7] * az
        bz = R[2] * ax + R[5] * ay + R[8] * az
        E, k = R_est, self._scale
        mx = v_est[0] - k * (E[0] * bx + E[1] * by + E[2] * bz)
        my = v_est[1] - k * (E[3] * bx + E[4] * by + E[5] * bz)
        self._wx += self._alpha * (mx - self._wx)
        self._wy += self._alpha * (my - self._wy)

    def estimate(self) -> np.ndarray | None:
        """The horizontal wind (3-vector, z = 0), or None before take-off or with no drag model."""
        if not (self.cfg.enabled and self._airborne):
            return None
        return np.array([self._wx, self._wy, 0.0])
