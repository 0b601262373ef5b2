"""Errors of an autopilot's state estimate as processes in time, not white noise.

An EKF fusing GNSS, barometer, compass and IMU (ArduCopter's EKF3) reports a position that wanders
by decimetres over tens of seconds, a velocity whose error is correlated over about a second, an
attitude that is off by a fraction of a degree in tilt and more in heading, and body rates with the
gyro's noise and a slowly drifting bias.  Each of these is modelled as a first-order Gauss-Markov
process per axis, exactly discretised at the control period:

    x[k+1] = a x[k] + sqrt(1 - a^2) sigma w[k],   a = exp(-dt / tau),   w[k] ~ N(0, 1)

started from its stationary distribution N(0, sigma^2), so the configured sigma holds from the first
tick.  Its autocorrelation is exp(-|lag| / tau).

A first-order process has no derivative: at every tick it steps by sigma sqrt(2 dt / tau), which
for a GNSS position error is a centimetre per 10 ms, or a jittering velocity whose rate of change
the velocity loop's D term turns into attitude noise.  An EKF's reported state is smooth: its
output predictor follows the filter through a first-order lag (EKF3's EK3_TAU_OUTPUT).  So the
position, velocity and attitude errors are such a process passed through that lag
(:class:`SmoothedGaussMarkov`), the driving process's size and time scale chosen so that the
smoothed error has the configured sigma and falls to 1/e of its autocorrelation at the
configured tau.  The gyro's bias and noise are the sensor's own and are not smoothed.

Position and velocity errors are coupled as in an EKF: between fixes its position is the integral
of its velocity, so the velocity error carries the position off, and the fixes pull it back with
the filter's position time constant T (``position_pull_tau_s``).  The position error is the fixes'
own slow wander plus that drift q (:class:`VelocityDrift`):

    dq/dt = e_v - q / T

Over the second of a run-in the position estimate therefore moves as the velocity estimate says,
and a target's position measured from it carries the vehicle's velocity error as well: the two
cancel in a velocity command fed forward from it, as they do in flight.  (Independent processes
would have a vehicle that drifts from a target whose measured motion does not show it.)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from aircatch.config.models import EstimatorErrorParams

Vec3 = tuple[float, float, float]


class GaussMarkov:
    """First-order Gauss-Markov processes, one per element of ``sigma``, stepped together.

    Parameters
    ----------
    sigma : (n,) array_like
        Stationary standard deviation of each process (its unit).
    tau_s : (n,) array_like
        Correlation time of each process (s, > 0).
    dt_s : float
        Step (s).
    rng : numpy.random.Generator
        Source of the driving noise; the initial state is drawn from it too.
    """

    def __init__(self, sigma, tau_s, dt_s: float, rng: np.random.Generator) -> None:
        sigma = np.asarray(sigma, dtype=float)
        tau = np.asarray(tau_s, dtype=float)
        if sigma.shape != tau.shape or np.any(sigma < 0) or np.any(tau <= 0) or dt_s <= 0:
            raise ValueError(f"need sigma >= 0 and tau > 0 of one shape and dt > 0; got sigma {sigma}, "
                             f"tau {tau}, dt {dt_s}")
        self._a = np.exp(-dt_s / tau)
        # sqrt(1 - a^2) sigma, with 1 - a^2 = -expm1(-2 dt / tau): exact also for tau >> dt.
        self._b = sigma * np.sqrt(-np.expm1(-2.0 * dt_s / tau))
        self._rng = rng
        # Stationary start: x[0] ~ N(0, sigma^2).
        self.x = sigma * rng.normal(size=sigma.shape)

    def step(self) -> np.ndarray:
        """Advance one step and return the new state (n,)."""
        # x[k+1] = a x[k] + sqrt(1 - a^2) sigma w[k]
        self.x = self._a * self.x + self._b * self._rng.normal(size=self.x.shape)
        return self.x


def _driving_tau(tau: float, tau_out: float) -> float:
    """Correlation time of the driving process whose lagged output falls to 1/e at ``tau``.

    A first-order process of time T through a lag of time c has the autocorrelation
    (T e^(-s/T) - c e^(-s/c)) / (T - c), which grows with T; it is solved for T by bisection.
    """
    def r(T: float) -> float:
        if abs(T - tau_out) < 1e-9 * tau_out:
            return (1 + tau / tau_out) * math.exp(-tau / tau_out)
        return (T * math.exp(-tau / T) - tau_out * math.exp(-tau / tau_out)) / (T - tau_out)

    lo, hi = 1e-9 * tau, tau
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if r(mid) < math.exp(-1.0) else (lo, mid)
    return 0.5 * (lo + hi)


class SmoothedGaussMarkov:
    """First-order Gauss-Markov processes seen through a first-order lag of time ``tau_out_s``,
    so that each output has stationary standard deviation ``sigma`` and its autocorrelation falls
    to 1/e at ``tau_s`` (> ``tau_out_s``).

    Discretised exactly: x[k+1] = a x[k] + b w[k] (the driving process), y[k+1] = c y[k] +
    (1 - c) x[k+1] (the output); started from their joint stationary distribution.
    """

    def __init__(self, sigma, tau_s, tau_out_s: float, dt_s: float, rng: np.random.Generator) -> None:
        sigma = np.asarray(sigma, dtype=float)
        tau = np.asarray(tau_s, dtype=float)
        if sigma.shape != tau.shape or np.any(sigma < 0) or np.any(tau <= tau_out_s) or not tau_out_s > 0 \
                or dt_s <= 0:
            raise ValueError(f"need sigma >= 0 and tau > tau_out > 0 of one shape and dt > 0; got sigma "
                             f"{sigma}, tau {tau}, tau_out {tau_out_s}, dt {dt_s}")
        T = np.array([_driving_tau(float(t), tau_out_s) for t in tau])
        a = np.exp(-dt_s / T)
        c = math.exp(-dt_s / tau_out_s)
        # var(y) = (1 - c)^2 var(x) (1 + a c) / ((1 - a c)(1 - c^2)), the AR(1) x through the lag.
        gain = (1 - c) ** 2 * (1 + a * c) / ((1 - a * c) * (1 - c * c))
        sigma_x = sigma / np.sqrt(gain)
        self._a, self._c = a, c
        self._b = sigma_x * np.sqrt(-np.expm1(-2.0 * dt_s / T))
        self._rng = rng
        # cov(x, y) = (1 - c) var(x) / (1 - a c); x given y is normal with the rest of its variance.
        cov_xy = (1 - c) * sigma_x ** 2 / (1 - a * c)
        self.y = sigma * rng.normal(size=sigma.shape)
        safe = np.where(sigma > 0, sigma, 1.0)
        rest = np.sqrt(np.maximum(sigma_x ** 2 - (cov_xy / safe) ** 2, 0.0))
        self._x = np.where(sigma > 0, cov_xy / safe ** 2, 0.0) * self.y + rest * rng.normal(size=sigma.shape)

    def step(self) -> np.ndarray:
        """Advance one step and return the smoothed state (n,)."""
        # x[k+1] = a x[k] + b w[k] ; y[k+1] = c y[k] + (1 - c) x[k+1]
        self._x = self._a * self._x + self._b * self._rng.normal(size=self._x.shape)
        self.y = self._c * self.y + (1 - self._c) * self._x
        return self.y


class VelocityDrift:
    """The position error a velocity error integrates into, pulled back by the fixes.

    Per axis, dq/dt = e_v - q / T with e_v held over each step (exact for it):

        q[k+1] = g q[k] + T (1 - g) e_v[k+1],   g = exp(-dt / T)

    started from zero: the drift builds up from the velocity error within T, during the take-off.
    """

    def __init__(self, tau_s: float, dt_s: float) -> None:
        if not tau_s > 0 or not dt_s > 0:
            raise ValueError(f"need tau > 0 and dt > 0; got tau {tau_s}, dt {dt_s}")
        self._g = math.exp(-dt_s / tau_s)
        self._h = tau_s * -math.expm1(-dt_s / tau_s)
        self.q = np.zeros(3)

    def step(self, e_v: np.ndarray) -> np.ndarray:
        """Advance one step under the velocity error ``e_v`` (3,) and return the drift (3,)."""
        self.q = self._g * self.q + self._h * e_v
        return self.q


class OwnStateError(NamedTuple):
    """The estimator's error in one control period (estimate minus truth)."""

    p_W: Vec3      # position (m, world ENU)
    v_W: Vec3      # velocity (m/s, world)
    theta_W: Vec3  # attitude, a small rotation (rad, world): tilt about x and y, heading about z
    omega_B: Vec3  # body rates: gyro bias plus gyro white noise (rad/s, body FLU)


class EstimatorErrors:
    """The error processes of one vehicle's own-state estimate, stepped once per control period.

    Parameters
    ----------
    params : EstimatorErrorParams
        Resolved sigmas and correlation times (see :class:`aircatch.config.models.EstimatorErrorConfig`).
    dt_s : float
        Control period (s).
    rng : numpy.random.Generator
        Used by these processes alone, so that the errors at a tick depend only on its seed and the
        number of ticks.
    """

    def __init__(self, params: EstimatorErrorParams, dt_s: float, rng: np.random.Generator) -> None:
        p, d = params, math.radians
        sigma = [p.horizontal_sigma_m] * 2 + [p.vertical_sigma_m] + [p.velocity_sigma_mps] * 3 \
            + [d(p.roll_pitch_sigma_deg)] * 2 + [d(p.yaw_sigma_deg)]
        tau = [p.horizontal_tau_s] * 2 + [p.vertical_tau_s] + [p.velocity_tau_s] * 3 \
            + [p.roll_pitch_tau_s] * 2 + [p.yaw_tau_s]
        self._estimate = SmoothedGaussMarkov(sigma, tau, p.output_tau_s, dt_s, rng)
        self._drift = VelocityDrift(p.position_pull_tau_s, dt_s)
        self._bias = GaussMarkov([d(p.gyro_bias_sigma_deg_s)] * 3, [p.gyro_bias_tau_s] * 3, dt_s, rng)
        # White noise of density N sampled once per period dt has the standard deviation
        # N / sqrt(dt) (the discretisation of PX4's gazebo_imu_plugin).
        self._gyro_white = d(p.gyro_noise_deg_s_rthz) / math.sqrt(dt_s)
        self._rng = rng

    def step(self) -> OwnStateError:
        """Advance one control period and return the errors for it."""
        y = self._estimate.step()
        x = y.tolist()
        q = self._drift.step(y[3:6]).tolist()
        g = self._bias.step().tolist()
        w = (self._gyro_white * self._rng.normal(size=3)).tolist()
        return OwnStateError((x[0] + q[0], x[1] + q[1], x[2] + q[2]), (x[3], x[4], x[5]), (x[6], x[7], x[8]),
                             (g[0] + w[0], g[1] + w[1], g[2] + w[2]))
