"""A camera orbiting a point: look-at point, distance, azimuth and elevation, as MuJoCo's free
camera (``mjvCamera`` of type ``mjCAMERA_FREE``) places it.

MuJoCo's ``mjv_updateCamera`` (engine_vis_visualize.c) puts a free camera's eye at
``lookat - distance * forward`` with ``forward = (cos el cos az, cos el sin az, sin el)`` and
``up = (-sin el cos az, -sin el sin az, cos el)``, angles in degrees there; here they are radians
(DESIGN.md) and the rig converts.  :func:`orbit_pose` gives the same pose with OpenCV camera axes,
so the pinhole model of :mod:`aircatch.geometry.pinhole` projects into the rendered image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OrbitView:
    """Where an orbiting camera stands and looks.

    ``lookat_W`` (3,) the point at the image centre (m, world); ``distance_m`` from it to the eye;
    ``azimuth_rad`` the heading of the viewing direction, from world x towards y; ``elevation_rad``
    its angle above the horizontal (negative looks down).
    """

    lookat_W: np.ndarray
    distance_m: float
    azimuth_rad: float
    elevation_rad: float


def orbit_forward(azimuth_rad: float, elevation_rad: float) -> np.ndarray:
    """Unit viewing direction (3,) in the world of a camera at this azimuth and elevation."""
    ce = math.cos(elevation_rad)
    return np.array([ce * math.cos(azimuth_rad), ce * math.sin(azimuth_rad), math.sin(elevation_rad)])


def orbit_rotation(azimuth_rad: float, elevation_rad: float) -> np.ndarray:
    """R_WC (3, 3): OpenCV camera axes (columns right, down, forward) of an orbiting camera, its
    image upright (MuJoCo's ``up`` is the image's up, ``-y`` here)."""
    f = orbit_forward(azimuth_rad, elevation_rad)
    se = math.sin(elevation_rad)
    up = np.array([-se * math.cos(azimuth_rad), -se * math.sin(azimuth_rad), math.cos(elevation_rad)])
    return np.column_stack([np.cross(f, up), -up, f])


def orbit_pose(view: OrbitView) -> tuple[np.ndarray, np.ndarray]:
    """(R_WC (3, 3) with OpenCV axes, eye p_W (3,)) of an orbiting camera."""
    f = orbit_forward(view.azimuth_rad, view.elevation_rad)
    return orbit_rotation(view.azimuth_rad, view.elevation_rad), np.asarray(view.lookat_W, float) - view.distance_m * f
