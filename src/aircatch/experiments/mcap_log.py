"""MCAP log of a run with ROS 2 message types, so Foxglove (or ros2 bag tools) open it.

Topics: ``/tf`` (world -> each UAV, the target and the ball), ``/<uav>/pose``,
``/<uav>/ball_estimate`` (the UAV's world-frame ball estimate), ``/<uav>/mission_state``,
``/events`` and, in render mode, ``/<uav>/<camera>/image/compressed`` (JPEG, at a reduced rate).
Times are simulation time from 0.  mcap-ros2-support serialises CDR from the message
definitions below, which are the standard ROS 2 ones.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from mcap_ros2.writer import Writer

_TIME = "int32 sec\nuint32 nanosec"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id"
_POINT = "float64 x\nfloat64 y\nfloat64 z"
_QUAT = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1"
_POSE = "Point position\nQuaternion orientation"
_VEC = "float64 x\nfloat64 y\nfloat64 z"
_TRANSFORM = "Vector3 translation\nQuaternion rotation"


def _defs(main: str, *deps: tuple[str, str]) -> str:
    sep = "=" * 80
    return main + "".join(f"\n{sep}\nMSG: {name}\n{text}" for name, text in deps)


_DEPS_HEADER = (("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME))
SCHEMAS = {
    "geometry_msgs/PoseStamped": _defs("std_msgs/Header header\ngeometry_msgs/Pose pose", *_DEPS_HEADER,
                                       ("geometry_msgs/Pose", _POSE), ("geometry_msgs/Point", _POINT),
                                       ("geometry_msgs/Quaternion", _QUAT)),
    "geometry_msgs/PointStamped": _defs("std_msgs/Header header\ngeometry_msgs/Point point", *_DEPS_HEADER,
                                        ("geometry_msgs/Point", _POINT)),
    "std_msgs/String": "string data",
    "sensor_msgs/CompressedImage": _defs("std_msgs/Header header\nstring format\nuint8[] data", *_DEPS_HEADER),
    "tf2_msgs/TFMessage": _defs("geometry_msgs/TransformStamped[] transforms",
                                ("geometry_msgs/TransformStamped",
                                 "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform"),
                                *_DEPS_HEADER, ("geometry_msgs/Transform", _TRANSFORM),
                                ("geometry_msgs/Vector3", _VEC), ("geometry_msgs/Quaternion", _QUAT)),
}


def _stamp(t: float) -> dict:
    sec = int(t)
    return {"sec": sec, "nanosec": int(round((t - sec) * 1e9)) % 1_000_000_000}


def _quat(q) -> dict:
    w, x, y, z = (float(v) for v in q)
    return {"x": x, "y": y, "z": z, "w": w}


class McapLog:
    """Writes a run's MCAP file; call the ``write_*`` methods with simulation times."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._w = Writer(self._f)
        self._schemas = {name: self._w.register_msgdef(name, text) for name, text in SCHEMAS.items()}
        self.messages = 0

    def _put(self, topic: str, schema: str, msg: dict, t: float) -> None:
        ns = int(round(t * 1e9))
        self._w.write_message(topic, self._schemas[schema], msg, log_time=ns, publish_time=ns)
        self.messages += 1

    def poses(self, t: float, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """World poses (p_W, q_WB (w, x, y, z)) of named bodies: one /tf message and one
        PoseStamped per body."""
        tfs = []
        for name, (p, q) in poses.items():
            tr = {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}
            tfs.append({"header": {"stamp": _stamp(t), "frame_id": "world"}, "child_frame_id": name,
                        "transform": {"translation": tr, "rotation": _quat(q)}})
            self._put(f"/{name}/pose", "geometry_msgs/PoseStamped",
                      {"header": {"stamp": _stamp(t), "frame_id": "world"},
                       "pose": {"position": tr, "orientation": _quat(q)}}, t)
        self._put("/tf", "tf2_msgs/TFMessage", {"transforms": tfs}, t)

    def point(self, t: float, topic: str, p: np.ndarray) -> None:
        self._put(topic, "geometry_msgs/PointStamped",
                  {"header": {"stamp": _stamp(t), "frame_id": "world"},
                   "point": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}}, t)

    def text(self, t: float, topic: str, text: str) -> None:
        self._put(topic, "std_msgs/String", {"data": text}, t)

    def image(self, t: float, topic: str, rgb: np.ndarray, frame_id: str) -> None:
        ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 80])
        if ok:
            self._put(topic, "sensor_msgs/CompressedImage",
                      {"header": {"stamp": _stamp(t), "frame_id": frame_id}, "format": "jpeg",
                       "data": jpg.tobytes()}, t)

    def close(self) -> None:
        self._w.finish()
        self._f.close()
