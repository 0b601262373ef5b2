"""What a real camera does to an image after the optics: defocus blur, motion blur, an
exposure that is off, sensor noise.  Drawn per frame for data sets, or once per camera for a
run or a sequence (a camera's focus and exposure hold for a while).

Shared by the synthetic data sets (``aircatch dataset render``), the camera model's fit and the
rendered cameras of render-mode missions, so that all three see the same kind of images.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class AugmentSettings:
    """Image degradations applied after rendering (each drawn per frame).

    ``exposure_prob``: share of frames whose exposure is off by a gain drawn log-uniformly in
    ``exposure_gain`` (over-exposure clips at white and washes out the ball's red).  Off by
    default, so the data sets made before it existed render the same from the same seed.
    """

    blur_prob: float = 0.5
    blur_sigma_px: tuple[float, float] = (0.3, 1.2)
    motion_blur_prob: float = 0.2
    motion_blur_px: tuple[int, int] = (3, 7)
    noise_sigma: tuple[float, float] = (0.0, 6.0)
    exposure_prob: float = 0.0
    # About +-0.7 EV: how far a webcam's automatic exposure can be off for a moment when the view
    # swings between sky and ground (a chosen range, not a measured one).
    exposure_gain: tuple[float, float] = (0.6, 1.6)


@dataclass(frozen=True)
class Degradation:
    """One draw of :class:`AugmentSettings`: what :func:`apply_degradation` does to a frame.
    ``motion_kernel`` is None or a normalised (n, n) line kernel; ``noise_sigma`` is in grey
    levels; ``gain`` multiplies the image before noise."""

    blur_sigma_px: float | None
    motion_kernel: np.ndarray | None
    noise_sigma: float
    gain: float = 1.0


def draw_degradation(rng: np.random.Generator, s: AugmentSettings = AugmentSettings()) -> Degradation:
    """Draw a frame's degradation from ``s``."""
    sigma_b = float(rng.uniform(*s.blur_sigma_px)) if rng.uniform() < s.blur_prob else None
    kernel = None
    if rng.uniform() < s.motion_blur_prob:
        n = int(rng.integers(s.motion_blur_px[0], s.motion_blur_px[1] + 1))
        k = np.zeros((n, n), np.float32)
        k[n // 2, :] = 1.0 / n
        M = cv2.getRotationMatrix2D(((n - 1) / 2, (n - 1) / 2), rng.uniform(0, 180), 1.0)
        k = cv2.warpAffine(k, M, (n, n))
        kernel = k / max(k.sum(), 1e-6)
    sigma_n = float(rng.uniform(*s.noise_sigma))
    gain = 1.0
    # Drawn last and only when enabled: the streams of the other draws stay as they were.
    if s.exposure_prob > 0 and rng.uniform() < s.exposure_prob:
        lo, hi = s.exposure_gain
        gain = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    return Degradation(sigma_b, kernel, sigma_n, gain)


def apply_degradation(image: np.ndarray, rng: np.random.Generator, d: Degradation) -> np.ndarray:
    """Blur (Gaussian, then linear motion), exposure gain and Gaussian noise (drawn from
    ``rng``) on an (H, W, 3) uint8 image."""
    img = image.astype(np.float32)
    if d.blur_sigma_px is not None:
        img = cv2.GaussianBlur(img, (0, 0), d.blur_sigma_px)
    if d.motion_kernel is not None:
        img = cv2.filter2D(img, -1, d.motion_kernel)
    if d.gain != 1.0:
        img = img * np.float32(d.gain)
    if d.noise_sigma > 0:
        img = img + rng.normal(0.0, d.noise_sigma, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
