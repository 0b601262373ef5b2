"""Onboard cameras for the real-time runner: frames from V4L2 devices, video files or the
simulator's feed, through the image pipeline, into the :class:`~aircatch.sensors.ball_camera.BallCamera`
protocol the agents read.

The camera's pose at each frame comes from the vehicle's reported state and the camera's mount
(body, or inside the basket at the end of the arm, whose extension is estimated from the commanded
one and the rack's speed) through :mod:`aircatch.sensors.camera_pose`, the code the simulated
cameras use too.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from aircatch.config.models import CameraConfig
from aircatch.errors import AircatchError, FrameError
from aircatch.geometry.pinhole import intrinsics_from_fovy
from aircatch.messages import CameraIntrinsics, CameraObservation, VehicleState
from aircatch.onboard.camera_feed import FeedReceiver, parse_feed_address
from aircatch.sensors.camera_pose import CameraMountModel
from aircatch.vehicle.mavlink_config import CalibrationConfig

log = logging.getLogger("aircatch.camera")
_DOWN_W = np.array([0.0, 0.0, -1.0])


class CameraSourceError(AircatchError):
    """A camera device or video file cannot be opened or read."""


# ----------------------------------------------------------------------------- the frames
class RawFrame:
    """What a source delivers: an RGB image, or (simulator feed, model mode) detections; the
    intrinsics when the source knows them."""

    __slots__ = ("seq", "image", "detections", "intrinsics", "drone_boxes", "t_boot")

    def __init__(self, seq: int, image=None, detections=None, intrinsics=None, drone_boxes=(),
                 t_boot: float | None = None) -> None:
        self.seq, self.image, self.detections, self.intrinsics, self.drone_boxes = \
            seq, image, detections, intrinsics, drone_boxes
        # Capture time on the autopilot's clock (s since its boot), where the source knows it.
        self.t_boot = t_boot


class DeviceSource:
    """A live camera (V4L2 device path or index) read by a thread that keeps the newest frame:
    the agent never processes a stale frame from the driver's queue."""

    def __init__(self, device: str, width: int, height: int, fps: float = 30.0) -> None:
        dev: int | str = int(device) if device.isdigit() else device
        self.cap = cv2.VideoCapture(dev, cv2.CAP_V4L2) if isinstance(dev, int) or str(dev).startswith("/dev/") \
            else cv2.VideoCapture(dev)
        if not self.cap.isOpened():
            raise CameraSourceError(f"cannot open camera device {device!r}")
        self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        self.cap.set(cv2.CAP_PROP_FPS, fps)
        self.cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self.name = str(device)
        self.ended = False
        self._lock = threading.Lock()
        self._latest: RawFrame | None = None
        self._seq = 0
        self._given = 0
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, name=f"camera-{device}", daemon=True)
        self._th.start()

    def _run(self) -> None:
        fails = 0
        while not self._stop.is_set():
            ok, bgr = self.cap.read()
            if not ok:
                fails += 1
                if fails > 50:
                    log.error("camera %s: no frames", self.name)
                    self.ended = True
                    return
                time.sleep(0.02)
                continue
            fails = 0
            with self._lock:
                self._seq += 1
                self._latest = RawFrame(self._seq, image=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))

    def read(self) -> RawFrame | None:
        with self._lock:
            f = self._latest
        if f is None or f.seq == self._given:
            return None
        self._given = f.seq
        return f

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=1.0)
        self.cap.release()


class VideoFileSource:
    """A video file played against the mission clock: frame k is due at ``t0 + k / fps``; the
    newest due frame is returned, older ones are skipped (as a live camera drops them)."""

    def __init__(self, path: str | Path, clock: Callable[[], float]) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise CameraSourceError(f"video file not found: {self.path}")
        self.cap = cv2.VideoCapture(str(self.path))
        if not self.cap.isOpened():
            raise CameraSourceError(f"cannot open video file {self.path}")
        fps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and fps > 0 else 30.0
        self.clock = clock
        self.t0 = clock()
        self.name = self.path.name
        self._k = 0  # frames read so far
        self.ended = False

    def read(self) -> RawFrame | None:
        if self.ended:
            return None
        due = int(math.floor((self.clock() - self.t0) * self.fps + 1e-6))  # index of the frame due now
        if due < self._k:
            return None
        frame = None
        while self._k <= due:
            ok, bgr = self.cap.read()
            if not ok:
                self.ended = True
                break
            self._k += 1
            frame = bgr
        if frame is None:
            return None
        return RawFrame(self._k, image=cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))

    def close(self) -> None:
        self.cap.release()


class FeedSource:
    """One camera of the simulator's feed (several cameras share one :class:`FeedReceiver`)."""

    def __init__(self, receiver: FeedReceiver, camera: str) -> None:
        self.rx = receiver
        self.camera = camera
        self.name = f"sitl:{receiver.addr[0]}:{receiver.addr[1]}/{camera}"
        self.ended = False
        self._given = 0

    def read(self) -> RawFrame | None:
        self.rx.poll()
        got = self.rx.latest(self.camera)
        if got is None or got[0] == self._given:
            return None
        self._given = got[0]
        f = got[2]
        # The simulator's clock is its autopilots' (time_boot_ms is simulation time).
        return RawFrame(got[0], image=f.image, detections=f.detections, intrinsics=f.intrinsics,
                        drone_boxes=f.drone_boxes, t_boot=f.t_sim)

    def close(self) -> None:
        pass


class Undistorter:
    """Removes lens distortion so the pipeline sees the ideal pinhole of the same K."""

    def __init__(self, cal: CalibrationConfig) -> None:
        self.K = CameraIntrinsics(cal.width, cal.height, cal.fx, cal.fy, cal.cx, cal.cy)
        self.size = (cal.width, cal.height)
        dist = np.array(cal.distortion, float)
        self.active = bool(np.any(dist != 0))
        if self.active:
            self.map1, self.map2 = cv2.initUndistortRectifyMap(self.K.K, dist, None, self.K.K, self.size,
                                                               cv2.CV_16SC2)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        if image.shape[1] != self.size[0] or image.shape[0] != self.size[1]:
            raise FrameError(f"frame is {image.shape[1]}x{image.shape[0]}, the calibration is for "
                             f"{self.size[0]}x{self.size[1]}")
        if not self.active:
            return image
        return cv2.remap(image, self.map1, self.map2, cv2.INTER_LINEAR)


# ------------------------------------------------------------------------- the BallCamera
class OnboardBallCamera:
    """A :class:`~aircatch.sensors.ball_camera.BallCamera` over a frame source on a vehicle.

    Parameters
    ----------
    name : the camera (the scenario's name, which the agents use).
    source : DeviceSource, VideoFileSource or FeedSource.
    intrinsics : the camera's pinhole (after undistortion); a feed's own intrinsics win.
    mount : where the camera sits on the vehicle.
    vehicle : the vehicle the camera is on.  Its state at the frame's capture gives the pose:
        ``state_at_boot(t)`` for frames stamped on the autopilot's clock, ``state_at(t)`` for
        frames ``latency_s`` old, else the latest ``state()``.
    extension : callable giving the arm extension now (m).
    pipeline : the image pipeline (:class:`~aircatch.perception.cascade.BallCascade`) for sources
        that deliver images.
    undistort : lens correction for a calibrated real camera.
    keep_image : put the frame in the observation (videos, the dry run's overlay).
    """

    def __init__(self, name: str, source, intrinsics: CameraIntrinsics, mount: CameraMountModel,
                 vehicle, extension: Callable[[], float] = lambda: 0.0,
                 pipeline=None, undistort: Undistorter | None = None, keep_image: bool = False,
                 latency_s: float = 0.0) -> None:
        self.name = name
        self.source = source
        self.K = intrinsics
        self.mount = mount
        self.vehicle = vehicle
        self.latency_s = latency_s
        self._last_t = -math.inf
        self.extension = extension
        self.pipeline = pipeline
        self.undistort = undistort
        self.keep_image = keep_image
        self.last_frame_t = -math.inf
        self.last_t_boot: float | None = None  # the latest frame's capture time, autopilot clock
        self.last_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.n_frames = 0
        self.n_failures = 0

    @property
    def ended(self) -> bool:
        return bool(getattr(self.source, "ended", False))

    def observe(self, t: float) -> CameraObservation | None:
        f = self.source.read()
        if f is None:
            return None
        try:
            st, t_frame = self._state_at_frame(f, t)
        except AircatchError:
            return None  # no vehicle state yet: the pose is unknown
        self.last_frame_t = t
        # The frame's own time (capture), kept increasing for the tracker.
        t_frame = min(max(t_frame, self._last_t + 1e-4), t)
        self._last_t = t_frame
        self.n_frames += 1
        K = f.intrinsics or self.K
        pose = self.mount.pose(st, self.extension())
        R_WC, p_W = pose.R_WC, pose.p_W
        self.last_t_boot, self.last_pose = f.t_boot, (R_WC, p_W)
        image = f.image
        dets, boxes = f.detections, f.drone_boxes
        # Detections that came with the frame say nothing of whether a drone detector ran.
        checked = False
        if dets is None:
            if image is None:
                return None
            try:
                if self.undistort is not None:
                    image = self.undistort(image)
                if self.pipeline is None:
                    raise AircatchError(f"camera {self.name}: images need an image pipeline")
                res = self.pipeline.process(image, K, t_frame, R_WC.T @ _DOWN_W)
                dets, boxes, checked = res.detections, res.drone_boxes, res.drone_ran
            except (AircatchError, cv2.error, ValueError) as e:
                self.n_failures += 1
                if self.n_failures <= 3:
                    log.warning("camera %s: frame failed: %s", self.name, e)
                dets, boxes = (), ()
        dets = tuple(dataclasses.replace(d, t=t_frame) for d in dets)
        return CameraObservation(t=t_frame, camera=self.name, detections=dets, intrinsics=K, R_WC=R_WC, p_W=p_W,
                                 image=image if self.keep_image else None, drone_boxes=tuple(boxes),
                                 R_WB=pose.R_WB, p_WB=pose.p_WB, drone_checked=checked)

    def _state_at_frame(self, f: RawFrame, t: float) -> tuple[VehicleState, float]:
        v = self.vehicle
        if f.t_boot is not None and hasattr(v, "state_at_boot") and v.boot_offset() is not None:
            off = v.boot_offset()
            return v.state_at_boot(f.t_boot), f.t_boot - off
        if self.latency_s > 0 and hasattr(v, "state_at"):
            return v.state_at(t - self.latency_s), t - self.latency_s
        return v.state(), t

    def close(self) -> None:
        self.source.close()


def open_source(spec: str, cam: CameraConfig, clock: Callable[[], float],
                receivers: dict[tuple[str, int], FeedReceiver], calibration: CalibrationConfig | None):
    """A frame source from a command-line/config spec: ``sitl:HOST:PORT``, a device (``/dev/video0``
    or an index), or a video file."""
    if spec.startswith("sitl:"):
        addr = parse_feed_address(spec)
        rx = receivers.get(addr)
        if rx is None:
            rx = receivers[addr] = FeedReceiver(*addr)
        return FeedSource(rx, cam.name)
    if spec.isdigit() or spec.startswith("/dev/"):
        w, h = (calibration.width, calibration.height) if calibration else (cam.width, cam.height)
        return DeviceSource(spec, w, h)
    return VideoFileSource(spec, clock)


def ideal_intrinsics(cam: CameraConfig) -> CameraIntrinsics:
    """The scenario camera's ideal pinhole (the simulator renders with it)."""
    return intrinsics_from_fovy(cam.width, cam.height, cam.fovy_deg)
