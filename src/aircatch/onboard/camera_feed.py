"""The simulator's camera feed over UDP: what ``aircatch sitl`` sends in place of a real camera
and what ``aircatch fly --camera sitl:HOST:PORT`` receives.

One datagram per frame: a JSON header line, then (render mode) the JPEG image.  The header holds
the camera's name, the simulation time, its intrinsics and, in model mode, the detections of the
fast camera model (the image pipeline's output); in render mode the onboard computer runs the
image pipeline itself on the JPEG, as on hardware.  A receiver subscribes by sending any datagram
to the feed port, and again at least every few seconds.
"""

from __future__ import annotations

import json
import math
import socket
import time
from dataclasses import dataclass

import cv2
import numpy as np

from aircatch.errors import AircatchError
from aircatch.messages import BallDetection, CameraIntrinsics, CameraObservation

_VERSION = 1
MAX_DATAGRAM = 65000
# Numbers per detection row: u, v, diameter, score, border cut, cov_uv (3), diameter sigma.
_DET_FIELDS = 9
# Widest image a feed may describe (px): the scenario's camera bound.
_MAX_IMAGE_SIDE = 4096


class FeedError(AircatchError):
    """A camera feed datagram could not be decoded, or the feed address is invalid."""


@dataclass(frozen=True)
class FeedFrame:
    """One frame of the feed: camera name, simulation time (s), intrinsics, and either the
    detections (model mode) or the RGB image (render mode)."""

    camera: str
    t_sim: float
    intrinsics: CameraIntrinsics
    detections: tuple | None
    image: np.ndarray | None
    drone_boxes: tuple = ()


def _det_row(d: BallDetection) -> list:
    c = d.cov_uv
    return [round(d.u, 3), round(d.v, 3), round(d.diameter_px, 3), round(d.score, 4), int(d.border_cut),
            float(c[0, 0]), float(c[0, 1]), float(c[1, 1]), float(d.diameter_sigma_px)]


def encode_frame(obs: CameraObservation, with_image: bool, jpeg_quality: int = 85) -> bytes | None:
    """A datagram for one observation; None if the image does not fit in one datagram."""
    K = obs.intrinsics
    head = {"v": _VERSION, "cam": obs.camera, "t": obs.t,
            "K": [K.width, K.height, K.fx, K.fy, K.cx, K.cy],
            "dets": None if with_image else [_det_row(d) for d in obs.detections],
            "boxes": [list(map(float, b)) for b in obs.drone_boxes]}
    body = b""
    if with_image:
        if obs.image is None:
            raise FeedError(f"camera {obs.camera}: render mode needs the image")
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(obs.image, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        if not ok:
            raise FeedError(f"camera {obs.camera}: JPEG encoding failed")
        body = buf.tobytes()
    out = json.dumps(head, separators=(",", ":")).encode() + b"\n" + body
    return out if len(out) <= MAX_DATAGRAM else None


def _no_constant(name: str):
    raise ValueError(f"non-finite number {name}")


def _finite(x, what: str) -> float:
    v = float(x)
    if isinstance(x, bool) or not math.isfinite(v):
        raise ValueError(f"{what} is not a finite number: {x!r}")
    return v


def decode_frame(data: bytes) -> FeedFrame:
    """Inverse of :func:`encode_frame`; raises :class:`FeedError` on anything malformed: a header
    that is not a JSON object, a number that is not finite, intrinsics no camera has, a detection
    row of the wrong length, nesting deeper than the format has."""
    head_b, sep, body = data.partition(b"\n")
    if not sep:
        raise FeedError("camera feed datagram without a header line")
    try:
        h = json.loads(head_b, parse_constant=_no_constant)
        if not isinstance(h, dict):
            raise ValueError(f"the header is a {type(h).__name__}, not an object")
        if h.get("v") != _VERSION:
            raise FeedError(f"camera feed version {h.get('v')!r}, expected {_VERSION}")
        cam = h["cam"]
        if not isinstance(cam, str) or not cam:
            raise ValueError(f"camera name {cam!r}")
        w, hh, fx, fy, cx, cy = (_finite(x, "intrinsics") for x in h["K"])
        if not (0 < w <= _MAX_IMAGE_SIDE and 0 < hh <= _MAX_IMAGE_SIDE and fx > 0 and fy > 0):
            raise ValueError(f"intrinsics {h['K']!r}")
        K = CameraIntrinsics(int(w), int(hh), fx, fy, cx, cy)
        t = _finite(h["t"], "time")
        dets = None
        if h["dets"] is not None:
            rows = [[_finite(x, "detection") for x in r] for r in h["dets"]]
            if any(len(r) != _DET_FIELDS for r in rows):
                raise ValueError(f"a detection row is not {_DET_FIELDS} numbers")
            dets = tuple(BallDetection(t=t, u=r[0], v=r[1], diameter_px=r[2], score=r[3], border_cut=bool(r[4]),
                                       cov_uv=np.array([[r[5], r[6]], [r[6], r[7]]]), diameter_sigma_px=r[8])
                         for r in rows)
        boxes = tuple(tuple(_finite(x, "box") for x in b) for b in h.get("boxes", ()))
    except (ValueError, KeyError, TypeError, IndexError, RecursionError, AircatchError) as e:
        if isinstance(e, FeedError):
            raise
        raise FeedError(f"malformed camera feed header: {e}") from None
    image = None
    if dets is None:
        arr = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
        if arr is None:
            raise FeedError(f"camera {cam}: undecodable JPEG in the feed")
        image = cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)
    return FeedFrame(cam, t, K, dets, image, boxes)


def parse_feed_address(source: str) -> tuple[str, int]:
    """``sitl:HOST:PORT`` -> (HOST, PORT)."""
    parts = source.split(":")
    if len(parts) != 3 or parts[0] != "sitl":
        raise FeedError(f"a simulator camera feed is sitl:HOST:PORT, got {source!r}")
    try:
        return parts[1], int(parts[2])
    except ValueError:
        raise FeedError(f"bad port in {source!r}") from None


class FeedReceiver:
    """The onboard end of a feed: subscribes and keeps the latest frame of each camera.

    ``poll()`` reads what has arrived (non-blocking); :meth:`latest` gives a camera's newest frame
    with its arrival sequence number, so a consumer can tell a new frame from one already seen.
    """

    def __init__(self, host: str, port: int, resubscribe_s: float = 1.0) -> None:
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind((host, 0))
        self.sock.setblocking(False)
        self.resubscribe_s = resubscribe_s
        self._last_sub = -math.inf
        self._latest: dict[str, tuple[int, float, FeedFrame]] = {}
        self._seq = 0
        self.malformed = 0
        self.received = 0

    def poll(self) -> None:
        now = time.monotonic()
        if now - self._last_sub > self.resubscribe_s:
            self._last_sub = now
            try:
                self.sock.sendto(b"subscribe", self.addr)
            except OSError:
                pass
        while True:
            try:
                data, _ = self.sock.recvfrom(MAX_DATAGRAM + 1024)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable before the simulator is up
                break
            try:
                f = decode_frame(data)
            except FeedError:
                self.malformed += 1
                continue
            self._seq += 1
            self.received += 1
            self._latest[f.camera] = (self._seq, now, f)

    def latest(self, camera: str) -> tuple[int, float, FeedFrame] | None:
        """(sequence number, monotonic arrival time, frame) of a camera's newest frame."""
        return self._latest.get(camera)

    def close(self) -> None:
        self.sock.close()
