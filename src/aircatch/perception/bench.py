"""Benchmark of ball detection + tracking on synthetic 640x480 frames, one core.

Frames are painted once before timing (a sky/ground gradient with noise, a shaded red ball on a
closed path under a dark rod, and decoys: a red box, a red roof strip, an orange ball), so only
perception is timed.  Run ``python -m aircatch.perception.bench``.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from aircatch.messages import TrackState
from aircatch.perception.ball_detector import BallDetector
from aircatch.perception.tracker import BallTracker

_W, _H = 640, 480
_PERIOD = 120  # frames of the ball's closed path (4 s at 30 Hz)


def _disc(img: np.ndarray, u: float, v: float, d: float, rgb: tuple[float, float, float]) -> None:
    k = 16  # cv2 fixed point with shift=4: sub-pixel centre and radius
    cv2.circle(img, (int(round(u * k)), int(round(v * k))), int(round(d / 2 * k)), rgb, cv2.FILLED,
               cv2.LINE_AA, shift=4)


def _frames(rng: np.random.Generator) -> tuple[list[np.ndarray], np.ndarray]:
    y = np.linspace(0.0, 1.0, _H)[:, None, None]
    sky = np.array([110, 160, 230]) * (1 - 0.4 * y) + np.array([200, 215, 235]) * 0.4 * y
    ground = np.array([95, 120, 60]) + (y - 0.55) * np.array([60, 30, 10])
    base = (np.where(y < 0.55, sky, ground) * np.ones((1, _W, 1))).astype(np.float32)
    base[60:110, 520:570] = (200, 15, 15)  # red box
    base[440:, :260] = (180, 12, 12)  # red roof strip at the border
    base = np.clip(base, 0, 255).astype(np.uint8)
    _disc(base, 560.0, 330.0, 20.0, (220, 120, 30))  # orange ball
    frames, truth = [], []
    for k in range(_PERIOD):
        a = 2 * np.pi * k / _PERIOD
        u, v, d = 300 + 180 * np.cos(a), 230 + 110 * np.sin(a), 32 + 8 * np.sin(2 * a)
        img = base.copy()
        _disc(img, u, v, d, (150, 8, 8))
        _disc(img, u - 0.08 * d, v - 0.08 * d, 0.8 * d, (220, 14, 14))  # lit side
        cv2.rectangle(img, (int(u) - 1, 0), (int(u) + 1, int(v - 0.3 * d)), (40, 40, 45), cv2.FILLED)  # rod
        noise = rng.normal(0.0, 3.0, img.shape)
        frames.append(np.clip(img + noise, 0, 255).astype(np.uint8))
        truth.append((u, v, d))
    return frames, np.array(truth)


def bench_ball(n_frames: int = 300, seed: int = 0) -> dict:
    """Time detection + tracking per frame on one core.

    Returns
    -------
    dict with ``fps`` (frames/s of wall-clock time, detection + tracking), ``fps_cpu`` (the same
    in CPU time of this thread, which other load on a shared machine does not inflate),
    ``ms_per_frame``, ``detect_ms``, ``track_ms`` (wall clock), ``centre_error_px_median`` (track
    centre against the painted centre), ``frames_tracked`` (frames with a confirmed track) and
    ``n_frames``.
    """
    frames, truth = _frames(np.random.default_rng(seed))
    detector, tracker = BallDetector(), BallTracker()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        t_det = t_trk = 0.0
        errors = []
        cpu0 = time.thread_time()
        for k in range(n_frames):
            i = k % _PERIOD
            t0 = time.perf_counter()
            dets = detector.detect(frames[i], t=k / 30.0)
            t1 = time.perf_counter()
            track = tracker.step(k / 30.0, dets)
            t2 = time.perf_counter()
            t_det, t_trk = t_det + t1 - t0, t_trk + t2 - t1
            if track is not None and track.state is TrackState.CONFIRMED:
                errors.append(float(np.hypot(track.u - truth[i, 0], track.v - truth[i, 1])))
        cpu = time.thread_time() - cpu0
    finally:
        cv2.setNumThreads(threads)
    total = t_det + t_trk
    return {
        "n_frames": n_frames,
        "fps": n_frames / total,
        "fps_cpu": n_frames / cpu,
        "ms_per_frame": 1e3 * total / n_frames,
        "detect_ms": 1e3 * t_det / n_frames,
        "track_ms": 1e3 * t_trk / n_frames,
        "centre_error_px_median": float(np.median(errors)) if errors else float("nan"),
        "frames_tracked": len(errors),
    }


def bench_perception(n_frames: int = 300, drone_frames: int = 50) -> dict:
    """`aircatch bench perception`: frames/s of ball detection + tracking (:func:`bench_ball`) and
    of the drone detector (its own :func:`~aircatch.perception.drone_detector.bench_drone`), each
    on one core at 640x480.

    Raises
    ------
    ModelError
        If the drone detector's model cannot be loaded.
    """
    from aircatch.perception.drone_detector import bench_drone

    return {"ball": bench_ball(n_frames), "drone": bench_drone(drone_frames)}


if __name__ == "__main__":
    for key, value in bench_ball().items():
        print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
