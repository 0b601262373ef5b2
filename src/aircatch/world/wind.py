"""Wind acting on the bodies of the arena: mean wind, Dryden turbulence and discrete gusts.

All velocities are air velocities in the world frame (ENU, z up, m/s).  The mean wind is uniform
and horizontal (no shear model: the scenario gives one speed for the whole arena).  Turbulence is
the MIL-F-8785C low-altitude Dryden model [1]_ in the form of MathWorks' Dryden blocks [2]_, one
stream per body, the streams correlated by the bodies' separation (a grabber 2.5 m from the ball
flies in nearly the same eddies: at 8 m height Lu is 55 m); gusts are MIL-F-8785C "1 - cosine"
gusts [1]_ shared by the whole arena, because a gust is a large-scale structure that every body
meets at about the same time.

Turbulence axes follow [2]_ at low altitude: u along the mean wind direction, v horizontal and
perpendicular to it, w vertical.  We take v to the left of u and w up, so that (u, v, w) is
right-handed in ENU; [2]_ uses v right and w down, which is the same random process because every
component is a zero-mean Gaussian process with an even spectrum.

References
----------
.. [1] MIL-F-8785C, "Military Specification: Flying Qualities of Piloted Airplanes", US DoD,
   1980, sec. 3.7.2 (Dryden form, low-altitude scales) and 3.7.3 (discrete gust).
.. [2] MathWorks, Aerospace Blockset, "Dryden Wind Turbulence Model (Continuous)" and
   "Dryden Wind Turbulence Model (Discrete)" reference pages.
.. [3] C. F. Van Loan, "Computing integrals involving the matrix exponential", IEEE Trans.
   Automatic Control 23(3), 1978 (exact discrete process noise of a sampled linear system).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.special import gammainc

from aircatch.config.models import GustConfig, TurbulenceConfig, WindConfig
from aircatch.errors import InvalidStateError

FT_M = 0.3048
# [2] evaluates the low-altitude scales no lower than 10 ft: below that Lw = h goes to zero and
# the vertical spectrum degenerates.
MIN_ALTITUDE_M = 10.0 * FT_M
# The low-altitude form of [1] holds below 1000 ft; there Lu = Lv = Lw = h and
# sigma_u = sigma_v = sigma_w, so holding the 1000 ft values joins the isotropic
# medium-altitude form continuously.
MAX_ALTITUDE_M = 1000.0 * FT_M
# Frozen-turbulence (Taylor) time scales are L / V; a hovering body in still air has V = 0 and
# would see a frozen field, so V is floored at this speed (m/s).
MIN_AIRSPEED_MPS = 1.0
# The filter coefficients are recomputed when a body's altitude or airspeed has moved by more
# than this fraction since the last computation.  The state is kept normalised to unit
# covariance, so a retune changes only the time scale and the output scale, never the
# statistics, and 2 % moves sigma and L by at most about 2 %.
RETUNE_TOLERANCE = 0.02

_SQRT3_2 = math.sqrt(3.0) / 2.0
# Added to the diagonal of the bodies' correlation matrix before its Cholesky factor is taken.
_CORRELATION_JITTER = 1e-9


class DrydenScales(NamedTuple):
    """Dryden length scales and intensities at given altitudes.

    Attributes
    ----------
    length_m : np.ndarray, shape (n, 3)
        Scale lengths (Lu, Lv, Lw) in metres.
    sigma_mps : np.ndarray, shape (n, 3)
        Standard deviations (sigma_u, sigma_v, sigma_w) in m/s.
    """

    length_m: np.ndarray
    sigma_mps: np.ndarray


def dryden_scales(altitude_m: np.ndarray, w20_mps: float) -> DrydenScales:
    """MIL-F-8785C low-altitude Dryden scale lengths and intensities [1]_, [2]_.

    With h in feet, clamped to [10, 1000] ft::

        Lw = h,  Lu = Lv = h / (0.177 + 0.000823 h)^1.2
        sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

    Parameters
    ----------
    altitude_m : np.ndarray, shape (n,)
        Height above ground (m).
    w20_mps : float
        Wind speed at 20 ft (m/s).

    Returns
    -------
    DrydenScales
        Lengths in metres and standard deviations in m/s, columns (u, v, w).
    """
    # Column writes rather than np.clip and np.stack: the filter is retuned every few steps,
    # and those wrappers cost more than the arithmetic (the values are the same).
    h_ft = np.minimum(np.maximum(np.asarray(altitude_m, dtype=float), MIN_ALTITUDE_M), MAX_ALTITUDE_M) / FT_M
    k = 0.177 + 0.000823 * h_ft
    length = np.empty((h_ft.shape[0], 3))
    length[:, 0] = length[:, 1] = h_ft / k**1.2 * FT_M
    length[:, 2] = h_ft * FT_M
    sigma = np.empty((h_ft.shape[0], 3))
    sigma[:, 2] = 0.1 * w20_mps
    sigma[:, 0] = sigma[:, 1] = sigma[:, 2] / k**0.4
    return DrydenScales(length_m=length, sigma_mps=sigma)


def _check_positions(p, n: int) -> np.ndarray | None:
    if p is None:
        return None
    p = np.asarray(p, dtype=float)
    if p.shape != (n, 3):
        raise ValueError(f"positions_m must have shape ({n}, 3), got {p.shape}")
    if not math.isfinite(np.add.reduce(p, axis=None)):
        raise InvalidStateError(f"wind: positions_m must be finite, got {p.tolist()}")
    return p


def _check_inputs(altitude_m: np.ndarray, airspeed_mps: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    h = np.asarray(altitude_m, dtype=float)
    v = np.asarray(airspeed_mps, dtype=float)
    if h.shape != (n,) or v.shape != (n,):
        raise ValueError(
            f"altitude_m and airspeed_mps must have shape ({n},), got {h.shape} and {v.shape}")
    # One reduction per array on the hot path: a sum is finite only if every term is (a sum that
    # overflows also fails, and no altitude or airspeed near 1e308 is a valid state either).
    if not math.isfinite(np.add.reduce(h) + np.add.reduce(v)):
        raise InvalidStateError(
            f"wind: altitude_m and airspeed_mps must be finite, got altitude_m {h.tolist()} and "
            f"airspeed_mps {v.tolist()}")
    if np.minimum.reduce(v) < 0.0:
        raise InvalidStateError(f"wind: airspeed_mps is a magnitude and must be >= 0, got {v.tolist()}")
    return h, v


class DrydenTurbulence:
    """Dryden turbulence for ``n_bodies`` bodies, sampled exactly at ``dt``.

    Each axis is white noise shaped by the transfer functions of [2]_ (T = L / V)::

        Hu(s) = sigma_u sqrt(2 Lu / (pi V)) / (1 + T s)
        Hv(s) = sigma_v sqrt(Lv / (pi V)) (1 + sqrt(3) T s) / (1 + T s)^2    (Hw alike)

    The filters are realised with states normalised to unit stationary covariance: u is
    z' = -z/T + noise, and v, w are z = S^-1 x for the companion form x of Hv, with
    y = sigma (z1 + sqrt(3) z2) / 2.  With theta = dt / T, the samples of the continuous process
    obey exactly::

        u:     z[k+1] = e^-theta z[k] + sqrt(1 - e^-2theta) xi
        v, w:  z[k+1] = Phi z[k] + chol(I - Phi Phi') xi,
               Phi = e^-theta [[1 + theta, theta], [-theta, 1 - theta]]

    with xi ~ N(0, I) [3]_.  The process noise is the stationary covariance minus its propagated
    part, so the output has variance sigma^2 exactly, for every dt, and the autocorrelations are
    those of [1]_: exp(-tau/T) for u and (1 - tau/(2T)) exp(-tau/T) for v and w.  The states
    start drawn from the stationary distribution, so there is no transient.

    Bodies at positions ``p`` (given to :meth:`step`) share their eddies: the white noise driving
    each axis, and the states it starts from, are correlated between bodies i and j by
    exp(-|p_i - p_j| / L), L the mean of their scale lengths for that axis.  That is the Dryden
    longitudinal correlation at a separation along the wind [1]_, taken for any separation (an
    exponential kernel, positive definite in three dimensions); each body's own statistics are
    unchanged, and with equal time scales the bodies' outputs correlate as their noise does.
    Without positions the streams are independent.

    The airspeed used is V = max(airspeed, ``min_airspeed_mps``).  Per Taylor's frozen-turbulence
    hypothesis the time scale is L over the speed of the body through the air; the floor keeps a
    body that is still relative to the air from seeing a frozen field (see `WindField` for the
    floor it uses).

    Parameters
    ----------
    cfg : TurbulenceConfig
        ``w20_mps``, the wind speed at 20 ft, sets the intensities.
    n_bodies : int
        Number of turbulence streams, one per body.
    dt : float
        Sample time (s).
    direction_rad : float
        ENU azimuth, counter-clockwise from world x, that the mean wind blows towards: the u axis.
    rng : numpy.random.Generator
        Source of the white noise.
    min_airspeed_mps : float, optional
        Floor on V (m/s), > 0.
    """

    def __init__(self, cfg: TurbulenceConfig, n_bodies: int, dt: float, direction_rad: float,
                 rng: np.random.Generator, min_airspeed_mps: float = MIN_AIRSPEED_MPS) -> None:
        if not (isinstance(n_bodies, (int, np.integer)) and n_bodies >= 1):
            raise ValueError(f"n_bodies must be a positive integer, got {n_bodies!r}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        if not (math.isfinite(min_airspeed_mps) and min_airspeed_mps > 0.0):
            raise ValueError(f"min_airspeed_mps must be > 0, got {min_airspeed_mps!r}")
        self._n = int(n_bodies)
        self._dt = float(dt)
        self._w20 = cfg.w20_mps
        self._rng = rng
        c, s = math.cos(direction_rad), math.sin(direction_rad)
        # Columns: the u, v, w turbulence axes in ENU.
        self._R_WT = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        # Rows 0-4 hold [z; xi] -> z[k+1], rows 5-7 map the same to the ENU output, so that one
        # batched matmul per step advances every body and produces its output.
        self._M = np.zeros((self._n, 8, 10))
        # Column layout (n, 10, 1): the 5 states (u, v1, v2, w1, w2) then the 5 noise samples.
        self._y = np.empty((self._n, 10, 1))
        self._y[:, :5, 0] = rng.standard_normal((self._n, 5))
        self._lo = np.full(2 * self._n, np.inf)
        self._hi = np.full(2 * self._n, -np.inf)
        self._floor = np.concatenate([np.full(self._n, MIN_ALTITUDE_M), np.full(self._n, min_airspeed_mps)])
        self._ceil = np.concatenate([np.full(self._n, MAX_ALTITUDE_M), np.full(self._n, np.inf)])
        self._x = np.empty(2 * self._n)
        self._length = np.ones((self._n, 3))
        # The initial states are correlated once, at the first step given positions.
        self._start_correlated = False

    @property
    def n_bodies(self) -> int:
        return self._n

    def step(self, altitude_m: np.ndarray, airspeed_mps: np.ndarray,
             positions_m: np.ndarray | None = None) -> np.ndarray:
        """Advance by ``dt`` and return each body's turbulence velocity at the new time.

        Parameters
        ----------
        altitude_m : np.ndarray, shape (n,)
            Height of each body above ground (m).
        airspeed_mps : np.ndarray, shape (n,)
            Speed of each body relative to the mean wind (m/s, >= 0).
        positions_m : np.ndarray, shape (n, 3), optional
            Where the bodies are (m): their streams are correlated by separation.

        Returns
        -------
        np.ndarray, shape (n, 3)
            Turbulence velocity in ENU (m/s).

        Raises
        ------
        ValueError
            If an input does not have shape (n,).
        InvalidStateError
            If an input is not finite or an airspeed is negative.
        """
        h, v = _check_inputs(altitude_m, airspeed_mps, self._n)
        return self._advance(h, v, _check_positions(positions_m, self._n))

    def _advance(self, h: np.ndarray, v: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        n, x = self._n, self._x
        x[:n] = h
        x[n:] = v
        np.maximum(x, self._floor, out=x)
        np.minimum(x, self._ceil, out=x)
        if (x < self._lo).any() or (x > self._hi).any():
            self._retune(x[:n].copy(), x[n:].copy())
        self._y[:, 5:] = self._rng.standard_normal((n, 5, 1))
        if p is not None and n > 1:
            chol = self._separation_cholesky(p)
            if not self._start_correlated:
                self._start_correlated = True
                self._correlate(chol, self._y[:, :5, 0])
            self._correlate(chol, self._y[:, 5:, 0])
        out = np.matmul(self._M, self._y)
        self._y[:, :5] = out[:, :5]
        return out[:, 5:, 0]

    def _separation_cholesky(self, p: np.ndarray) -> np.ndarray:
        """(3, n, n): per axis (u, v, w), the Cholesky factor of exp(-|p_i - p_j| / L_ij)."""
        d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=2))
        L = self._length.T
        L_ij = 0.5 * (L[:, :, None] + L[:, None, :])
        # Bodies never share a point (they would be in contact); the jitter keeps the factor
        # defined for two placed a hair apart.
        C = np.exp(-d[None] / L_ij) + _CORRELATION_JITTER * np.eye(self._n)
        return np.linalg.cholesky(C)

    @staticmethod
    def _correlate(chol: np.ndarray, z: np.ndarray) -> None:
        """Mix ``z`` (n, 5: the u, v1, v2, w1, w2 channels, each independent across bodies) in
        place so that each axis's channels correlate across bodies as ``chol`` says."""
        z[:, 0] = chol[0] @ z[:, 0]
        z[:, 1:3] = chol[1] @ z[:, 1:3]
        z[:, 3:5] = chol[2] @ z[:, 3:5]

    def _retune(self, h: np.ndarray, v: np.ndarray) -> None:
        n = self._n
        scales = dryden_scales(h, self._w20)
        self._length = scales.length_m
        theta = v[:, None] * self._dt / scales.length_m                   # (n, 3)
        e = np.exp(-theta)
        M = self._M
        M[:] = 0.0
        # u: first-order Gauss-Markov.
        M[:, 0, 0] = e[:, 0]
        M[:, 0, 5] = np.sqrt(-np.expm1(-2.0 * theta[:, 0]))
        # v, w: Phi and the Cholesky factor of Q = I - Phi Phi'.  Q11 = 1 - e^-2t (1 + 2t + 2t^2)
        # is the regularised incomplete gamma P(3, 2t), which keeps its accuracy when theta is
        # small (Q11 ~ 4/3 theta^3) where the subtraction would not.
        t, et = theta[:, 1:], e[:, 1:]
        q11 = gammainc(3.0, 2.0 * t)
        q12 = 2.0 * t * t * et * et
        q22 = q11 + 4.0 * t * et * et
        l11 = np.sqrt(q11)
        l21 = q12 / l11
        l22 = np.sqrt(q22 - l21 * l21)
        for axis, (i, j) in enumerate(((1, 2), (3, 4))):
            M[:, i, i] = et[:, axis] * (1.0 + t[:, axis])
            M[:, i, j] = et[:, axis] * t[:, axis]
            M[:, j, i] = -et[:, axis] * t[:, axis]
            M[:, j, j] = et[:, axis] * (1.0 - t[:, axis])
            M[:, i, i + 5] = l11[:, axis]
            M[:, j, i + 5] = l21[:, axis]
            M[:, j, j + 5] = l22[:, axis]
        # Output in turbulence axes from the states, then rotated to ENU.
        C_T = np.zeros((n, 3, 5))
        C_T[:, 0, 0] = scales.sigma_mps[:, 0]
        C_T[:, 1, 1] = 0.5 * scales.sigma_mps[:, 1]
        C_T[:, 1, 2] = _SQRT3_2 * scales.sigma_mps[:, 1]
        C_T[:, 2, 3] = 0.5 * scales.sigma_mps[:, 2]
        C_T[:, 2, 4] = _SQRT3_2 * scales.sigma_mps[:, 2]
        C_W = self._R_WT @ C_T
        # The output is sampled after the update: y[k+1] = C z[k+1] = C [Phi G] [z[k]; xi].
        M[:, 5:, :] = C_W @ M[:, :5, :]
        ref = np.concatenate([h, v])
        self._lo = ref * (1.0 - RETUNE_TOLERANCE)
        self._hi = ref * (1.0 + RETUNE_TOLERANCE)


class GustGenerator:
    """Discrete "1 - cosine" gusts of MIL-F-8785C [1]_ arriving as a Poisson process.

    A gust starting at t0 adds, along ``direction_rad``::

        v(t) = A / 2 (1 - cos(2 pi (t - t0) / d)),   t0 <= t <= t0 + d

    Start times are a Poisson process with mean interval ``mean_interval_s`` (exponential
    inter-arrival times, not quantised to ``dt``); gusts that overlap add up, as independent
    arrivals would.  Gusts blow along the mean wind direction only: MIL-F-8785C applies the
    discrete gust along each turbulence axis separately, and the longitudinal one is the one
    that matters for a body holding position against the wind; the config has no field for a
    direction spread, so none is added.

    Parameters
    ----------
    cfg : GustConfig
        Amplitude A (m/s), duration d (s) and mean interval (s).
    dt : float
        Time step (s).
    direction_rad : float
        ENU azimuth, counter-clockwise from world x, that the gusts blow towards.
    rng : numpy.random.Generator
        Source of the arrival times.
    """

    def __init__(self, cfg: GustConfig, dt: float, direction_rad: float, rng: np.random.Generator) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self._amplitude = cfg.amplitude_mps
        self._duration = cfg.duration_s
        self._interval = cfg.mean_interval_s
        self._dt = float(dt)
        self._rng = rng
        self._u_W = np.array([math.cos(direction_rad), math.sin(direction_rad), 0.0])
        self._k = 0
        self._next_start = float(rng.exponential(self._interval))
        self._active: list[float] = []

    def step(self) -> np.ndarray:
        """Advance by ``dt`` and return the gust velocity at the new time.

        Returns
        -------
        np.ndarray, shape (3,)
            Gust velocity in ENU (m/s).
        """
        self._k += 1
        # Time from the step count, not a running sum, so long runs do not drift.
        t = self._k * self._dt
        while self._next_start <= t:
            self._active.append(self._next_start)
            self._next_start += float(self._rng.exponential(self._interval))
        d = self._duration
        self._active = [t0 for t0 in self._active if t - t0 <= d]
        if not self._active:
            return np.zeros(3)
        speed = sum(1.0 - math.cos(2.0 * math.pi * (t - t0) / d) for t0 in self._active)
        return (0.5 * self._amplitude * speed) * self._u_W


class WindField:
    """Air velocity at ``n_bodies`` bodies: mean wind + per-body Dryden turbulence + shared gusts.

    Turbulence and gusts draw from two generators spawned from ``rng``, so switching gusts on or
    off does not change the turbulence realisation of a seed.

    The turbulence time scale uses V = max(airspeed, mean wind speed, `MIN_AIRSPEED_MPS`): a body
    slow relative to the air (hovering in still air, or drifting with the wind) still sees the
    field change at least as fast as a fixed point in the mean wind does, and never sees a
    frozen one.

    Parameters
    ----------
    cfg : WindConfig
        Mean speed and direction (ENU azimuth the wind blows towards), turbulence, gusts.
    n_bodies : int
        Number of bodies, each with its own turbulence stream.
    dt : float
        Time step (s) of `step`.
    rng : numpy.random.Generator
        Seeded generator; the same seed gives the same wind.
    """

    def __init__(self, cfg: WindConfig, n_bodies: int, dt: float, rng: np.random.Generator) -> None:
        if not (isinstance(n_bodies, (int, np.integer)) and n_bodies >= 1):
            raise ValueError(f"n_bodies must be a positive integer, got {n_bodies!r}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self._n = int(n_bodies)
        self._dt = float(dt)
        self._k = 0
        psi = math.radians(cfg.direction_deg)
        self._mean_W = cfg.mean_speed_mps * np.array([math.cos(psi), math.sin(psi), 0.0])
        rng_turb, rng_gust = rng.spawn(2)
        self._turbulence = (
            DrydenTurbulence(cfg.turbulence, self._n, dt, psi, rng_turb,
                             min_airspeed_mps=max(MIN_AIRSPEED_MPS, cfg.mean_speed_mps))
            if cfg.turbulence.enabled else None)
        self._gusts = GustGenerator(cfg.gusts, dt, psi, rng_gust) if cfg.gusts.enabled else None

    @property
    def mean_W(self) -> np.ndarray:
        """Mean wind velocity (3,) in ENU (m/s)."""
        return self._mean_W.copy()

    @property
    def n_bodies(self) -> int:
        return self._n

    @property
    def time_s(self) -> float:
        """Time of the last value returned by `step` (s); 0 before the first step."""
        return self._k * self._dt

    def step(self, altitude_m: np.ndarray, airspeed_mps: np.ndarray,
             positions_m: np.ndarray | None = None) -> np.ndarray:
        """Advance by ``dt`` and return each body's air velocity at the new time.

        Parameters
        ----------
        altitude_m : np.ndarray, shape (n,)
            Height of each body above ground (m).
        airspeed_mps : np.ndarray, shape (n,)
            Speed of each body relative to the mean wind, ``|v_W - mean_W|`` (m/s, >= 0).
        positions_m : np.ndarray, shape (n, 3), optional
            The bodies' positions (m): their turbulence is correlated by separation
            (:class:`DrydenTurbulence`); independent without.

        Returns
        -------
        np.ndarray, shape (n, 3)
            Air velocity in ENU (m/s); exactly `mean_W` for every body when turbulence and gusts
            are disabled.

        Raises
        ------
        ValueError
            If an input does not have shape (n,).
        InvalidStateError
            If an input is not finite or an airspeed is negative.
        """
        h, v = _check_inputs(altitude_m, airspeed_mps, self._n)
        p = _check_positions(positions_m, self._n)
        self._k += 1
        base = self._mean_W if self._gusts is None else self._mean_W + self._gusts.step()
        if self._turbulence is None:
            return np.tile(base, (self._n, 1))
        return self._turbulence._advance(h, v, p) + base
