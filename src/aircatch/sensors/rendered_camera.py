"""The rendered camera: MuJoCo renders the UAV camera's image and the image pipeline (the ball
detector, with the drone detector as a second stage) finds the ball in it.

A frame that cannot be rendered or processed does not end a run: the camera delivers an
observation with no detections (and no image when rendering failed), counts the failure by its
kind and logs the first of each kind.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import Callable

import cv2
import numpy as np

from aircatch.errors import AircatchError
from aircatch.messages import CameraObservation
from aircatch.perception.cascade import BallCascade
from aircatch.sensors.camera_pose import CameraPose
from aircatch.sensors.image_degradation import Degradation, apply_degradation
from aircatch.world.cameras import CameraRig

log = logging.getLogger(__name__)
_DOWN_W = np.array([0.0, 0.0, -1.0])


class RenderedBallCamera:
    """A :class:`~aircatch.sensors.ball_camera.BallCamera` over rendered images.

    Parameters
    ----------
    rig : the world's cameras.
    name : the camera.
    rate_hz : frame rate; frames are due at t = 0, 1/rate, 2/rate, ...
    pose : the UAV's own estimate of this camera's pose at a time
        (:class:`~aircatch.sensors.camera_pose.EstimatedCameraPose`): the observation carries
        it, and the pipeline takes its sense of "down" from it.  The image is rendered from the
        camera's true pose.
    pipeline : the cascade that processes each frame (ball detector only if None).
    keep_image : put the rendered image in the observation (for videos).
    degradation : what the camera does to every frame after the optics (blur, exposure, noise),
        held for the run as a camera's focus and exposure are; None: clean renders.
    rng : the source of the degradation's noise (needed with a degradation).

    Attributes
    ----------
    n_frames : frames delivered.
    failures : frames whose render or processing failed, by exception type.
    last_error : message of the latest failure, or None.
    """

    def __init__(self, rig: CameraRig, name: str, rate_hz: float, pose: Callable[[float], CameraPose],
                 pipeline: BallCascade | None = None, keep_image: bool = True,
                 degradation: Degradation | None = None, rng: np.random.Generator | None = None) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        if degradation is not None and rng is None:
            raise ValueError("a degradation needs an rng for its noise")
        self.degradation = degradation
        self._rng = rng
        self.rig = rig
        self.name = name
        self.rate_hz = float(rate_hz)
        self.pose = pose
        self.pipeline = pipeline or BallCascade()
        self.keep_image = keep_image
        self.K = rig.intrinsics(name)  # an unknown camera fails here, not at the first frame
        self._k_next = 0
        self.n_frames = 0
        self.failures: Counter[str] = Counter()
        self.last_error: str | None = None

    @property
    def n_failures(self) -> int:
        return sum(self.failures.values())

    def observe(self, t: float) -> CameraObservation | None:
        """The frame due at ``t`` (the world's current time), or None when none is due."""
        if t + 1e-9 < self._k_next / self.rate_hz:
            return None
        self._k_next = int(math.floor(t * self.rate_hz + 1e-6)) + 1
        return self.capture(t)

    def capture(self, t: float) -> CameraObservation:
        """Render and process a frame now, regardless of the frame rate."""
        self.n_frames += 1
        est = self.pose(t)
        posed = dict(t=t, camera=self.name, R_WC=est.R_WC, p_W=est.p_W, R_WB=est.R_WB, p_WB=est.p_WB)
        try:
            frame = self.rig.render(self.name)
        # The renderer raises MuJoCo's and OpenGL's own exception types, which no layer above
        # the world can name; any of them costs this frame only.
        except Exception as e:  # noqa: BLE001
            self._failed("render", e)
            return CameraObservation(detections=(), intrinsics=self.K, **posed)
        pixels = frame.image if self.degradation is None else \
            apply_degradation(frame.image, self._rng, self.degradation)
        image = pixels if self.keep_image else None
        try:
            res = self.pipeline.process(pixels, frame.intrinsics, t, est.R_WC.T @ _DOWN_W)
        except (AircatchError, cv2.error, ValueError, FloatingPointError) as e:
            self._failed("pipeline", e)
            return CameraObservation(detections=(), intrinsics=frame.intrinsics, image=image, **posed)
        return CameraObservation(detections=res.detections, intrinsics=frame.intrinsics, image=image,
                                 drone_boxes=res.drone_boxes, drone_checked=res.drone_ran, **posed)

    def _failed(self, stage: str, e: Exception) -> None:
        key = f"{stage}:{type(e).__name__}"
        if key not in self.failures:
            log.warning("camera %s: %s failed (%s: %s); the frame has no detections",
                        self.name, stage, type(e).__name__, e)
        self.failures[key] += 1
        self.last_error = f"{key}: {e}"
