"""The linear Kalman filter's predict and update, for the image tracker and the world filter.

These are filterpy's ``KalmanFilter.predict`` and ``.update`` (as of filterpy 2.0): the same numpy
calls in the same order, so the same bits, less what this project does not use (control input,
fading memory, likelihoods, saved priors and posteriors).  filterpy is not imported because its
package imports scipy.stats, scipy.linalg and scipy.ndimage, seconds before a mission's first
step, and its bookkeeping copies cost more per call than the 6x6 algebra.
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaincinv


def chi2_ppf_3(p: float) -> float:
    """Quantile of the chi-square distribution with 3 degrees of freedom, for the filters'
    association and innovation gates: scipy.stats.chi2.ppf's own formula, without importing
    scipy.stats (seconds, before a mission's first step)."""
    return float(2 * gammaincinv(1.5, p))


class KalmanFilter:
    """State ``x`` (n,) and covariance ``P`` (n, n), measured through ``H`` (m, n) by default.

    The attributes are public, as filterpy's: the callers clamp or reset the state in place.
    """

    def __init__(self, x: np.ndarray, P: np.ndarray, H: np.ndarray) -> None:
        self.x = x
        self.P = P
        self.H = H
        self._I = np.eye(len(x))

    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        # x = F x ;  P = F P F' + Q
        self.x = np.dot(F, self.x)
        self.P = np.dot(np.dot(F, self.P), F.T) + Q

    def update(self, z: np.ndarray, R: np.ndarray, H: np.ndarray | None = None) -> None:
        """Fuse measurement ``z`` (m,) of covariance ``R`` (m, m), through ``H`` or the filter's."""
        if H is None:
            H = self.H
        # y = z - H x ;  S = H P H' + R ;  K = P H' S^-1 ;  x = x + K y
        y = z - np.dot(H, self.x)
        PHT = np.dot(self.P, H.T)
        S = np.dot(H, PHT) + R
        K = np.dot(PHT, np.linalg.inv(S))
        self.x = self.x + np.dot(K, y)
        # P = (I - K H) P (I - K H)' + K R K' (Joseph form)
        I_KH = self._I - np.dot(K, H)
        self.P = np.dot(np.dot(I_KH, self.P), I_KH.T) + np.dot(np.dot(K, R), K.T)
