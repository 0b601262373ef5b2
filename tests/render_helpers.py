"""Rendered scenes with ground truth for the perception tests: small sets made in the test."""

from __future__ import annotations

import numpy as np

from aircatch.experiments.synthetic import SyntheticViews, aim_camera
from aircatch.geometry.rotations import euler_to_matrix

CALM = {"mean_speed_mps": 0.0, "turbulence": {"enabled": False}, "gusts": {"enabled": False}}


def plain_scene(make_scenario):
    """One UAV with a body camera, the target hovering 8 m up, nothing else red in the world."""
    return make_scenario(
        target={"pattern": {"type": "hover", "center_m": [0.0, 0.0, 8.0]}},
        uavs=[{"name": "uav", "start_m": [-20.0, 5.0, 0.0],
               "cameras": [{"name": "cam", "position_m": [0.1, 0.0, 0.05]}]}])


def is_match(det, view, tol_frac: float = 0.5) -> bool:
    """Does a detection belong to a sphere view (centre within max(2.5 px, d/2), size within 2x)?"""
    return (np.hypot(det.u - view.u, det.v - view.v) <= max(2.5, tol_frac * view.d)
            and 0.5 <= det.diameter_px / view.d <= 2.0)


def hover_target(sv: SyntheticViews, swing_x: float = 0.0, swing_y: float = 0.0, yaw: float = 0.3) -> None:
    p = np.array(sv.scenario.target.pattern.center_m, float)
    sv.pose_target(p, euler_to_matrix(0.0, 0.0, yaw), swing_x, swing_y)


def look_from(sv: SyntheticViews, p_WC, target_W, u: float, v: float, roll: float = 0.0) -> None:
    """Place the camera at p_WC so that target_W is seen at pixel (u, v)."""
    p_WC = np.asarray(p_WC, float)
    sv.pose_camera(aim_camera(sv.K, p_WC, target_W, u, v, roll), p_WC)
