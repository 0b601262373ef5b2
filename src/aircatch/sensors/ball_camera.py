"""Cameras as the onboard perception sees them: a source of :class:`CameraObservation` at the
camera rate.  Two kinds share the protocol: the rendered camera (MuJoCo image -> image pipeline)
and the fast camera model (ground truth -> detections with fitted errors)."""

from __future__ import annotations

from typing import Protocol

from aircatch.messages import CameraObservation


class BallCamera(Protocol):
    """A camera of one UAV.  ``observe(t)`` returns the frame due at simulation time ``t`` or
    None when no new frame is due (the camera runs at its own rate)."""

    name: str

    def observe(self, t: float) -> CameraObservation | None:
        ...
