"""Line of sight: rays against oriented boxes, and how much of a sphere's image is visible.

Used by the simulated cameras for ground truth (is the ball in view, cut by the border, hidden
behind the target drone or a building?).  Pure numpy; occluders are oriented boxes, which is
coarse but enough for a drone's body and propellers, a building or a pole.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aircatch.geometry.pinhole import sphere_image_circle
from aircatch.messages import CameraIntrinsics


@dataclass(frozen=True)
class OrientedBox:
    """A box of half sizes ``half`` (3,) (m) centred at ``p_W`` (3,) with axes ``R_WO`` (3, 3)
    (columns: the box axes in the world frame)."""

    name: str
    p_W: np.ndarray
    R_WO: np.ndarray
    half: np.ndarray


def ray_box_distance(origin_W: np.ndarray, dirs_W: np.ndarray, box: OrientedBox) -> np.ndarray:
    """Distance along each ray to where it enters ``box`` (slab method), inf where it misses.

    Parameters
    ----------
    origin_W : (3,) common origin of the rays (m, world).
    dirs_W : (N, 3) unit directions (world).

    Returns
    -------
    (N,) distances (m); 0 for rays starting inside the box.
    """
    o = (np.asarray(origin_W, float) - box.p_W) @ box.R_WO  # origin in the box frame
    d = np.atleast_2d(dirs_W) @ box.R_WO
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-box.half - o) * inv
        t2 = (box.half - o) * inv
    # A ray parallel to a slab is inside it for all t (or never): NaN from 0 * inf.
    inside_slab = np.abs(o) <= box.half
    lo = np.where(np.isnan(t1), np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(np.isnan(t2), np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    t_in = np.max(lo, axis=1)
    t_out = np.min(hi, axis=1)
    hit = (t_out >= np.maximum(t_in, 0.0))
    return np.where(hit, np.maximum(t_in, 0.0), np.inf)


def _vogel_disc(n: int) -> np.ndarray:
    """(n, 2) points spread evenly over the unit disc (Vogel's sunflower spiral)."""
    k = np.arange(n) + 0.5
    r = np.sqrt(k / n)
    a = k * np.pi * (3.0 - np.sqrt(5.0))
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


_DISC = _vogel_disc(64)


@dataclass(frozen=True)
class SphereView:
    """How a sphere appears in a camera.

    Attributes
    ----------
    u, v, d : float
        The image circle a detector fits (px), see :func:`sphere_image_circle`.
    distance_m : float
        Camera centre to sphere centre (m).
    in_image : float
        Fraction of the circle's area inside the image, in [0, 1].
    visible : float
        Fraction of the circle's area inside the image and not hidden by an occluder.
    centre_occluded_by : str or None
        Name of the first occluder on the ray to the sphere's centre, None when it is clear.
    """

    u: float
    v: float
    d: float
    distance_m: float
    in_image: float
    visible: float
    centre_occluded_by: str | None

    @property
    def border_cut(self) -> bool:
        return self.in_image < 0.999


def sphere_view(K: CameraIntrinsics, R_WC: np.ndarray, p_WC: np.ndarray, centre_W: np.ndarray,
                diameter_m: float, occluders: tuple[OrientedBox, ...] = (),
                hidden_px: np.ndarray | None = None) -> SphereView | None:
    """Image circle, in-image and unoccluded fractions of a sphere; None when it is not wholly in
    front of the camera.

    The fractions are estimated on 64 points spread over the image circle: a point counts as
    visible when it lies in the image (within the pixel grid), not on a pixel that ``hidden_px``
    ((H, W) bool, e.g. the camera's own UAV in view) marks, and the ray through it reaches the
    sphere before any occluder.
    """
    centre_W = np.asarray(centre_W, float)
    try:
        u, v, d = sphere_image_circle(K, R_WC, p_WC, centre_W, diameter_m)
    except ValueError:
        return None
    dist = float(np.linalg.norm(centre_W - p_WC))
    pts = np.array([u, v]) + 0.5 * d * _DISC
    inside = ((pts[:, 0] >= -0.5) & (pts[:, 0] <= K.width - 0.5)
              & (pts[:, 1] >= -0.5) & (pts[:, 1] <= K.height - 0.5))
    in_image = float(inside.mean())
    blocked = np.zeros(len(pts), bool)
    if hidden_px is not None and inside.any():
        ij = np.round(pts[inside]).astype(int)
        ij[:, 0] = np.clip(ij[:, 0], 0, K.width - 1)
        ij[:, 1] = np.clip(ij[:, 1], 0, K.height - 1)
        blocked[np.nonzero(inside)[0]] = hidden_px[ij[:, 1], ij[:, 0]]
    centre_by = None
    r = 0.5 * diameter_m
    if occluders and not inside.any():
        # Nothing of it in the image, so nothing to hide but its centre, on one ray (most decoys
        # in front of a camera are off to the side of its view).
        to_c = (centre_W - p_WC) / dist
        for box in occluders:
            if (not _cannot_block(box, p_WC, to_c, dist, 1.0)
                    and ray_box_distance(p_WC, to_c[None], box)[0] < dist - r):
                centre_by = box.name
                break
    elif occluders:
        rays_C = np.column_stack([(pts[:, 0] - K.cx) / K.fx, (pts[:, 1] - K.cy) / K.fy,
                                  np.ones(len(pts))])
        rays_W = rays_C @ R_WC.T
        rays_W /= np.linalg.norm(rays_W, axis=1, keepdims=True)
        # Where each ray meets the sphere (closest approach for rays that graze past it).
        oc = centre_W - p_WC
        tc = rays_W @ oc
        miss2 = np.maximum(oc @ oc - tc * tc, 0.0)
        t_sphere = tc - np.sqrt(np.maximum(r * r - miss2, 0.0))
        to_centre = (oc / dist)[None]
        cos_spread = float(np.min(rays_W @ to_centre[0]))
        for box in occluders:
            if _cannot_block(box, p_WC, to_centre[0], dist, cos_spread):
                continue
            blocked |= ray_box_distance(p_WC, rays_W, box) < t_sphere
            if centre_by is None and ray_box_distance(p_WC, to_centre, box)[0] < dist - r:
                centre_by = box.name
    visible = float((inside & ~blocked).mean())
    return SphereView(float(u), float(v), float(d), dist, in_image, visible, centre_by)


# Margin (m, rad) by which a box must clear the rays before it is skipped, far above the rounding
# of the distances and angles it is compared with, far below any box or sphere of the scene.
_CULL_MARGIN = 1e-6


def _cannot_block(box: OrientedBox, p_WC: np.ndarray, to_centre: np.ndarray, dist: float,
                  cos_spread: float) -> bool:
    """Can no ray of :func:`sphere_view` meet ``box`` before the sphere?  Tested on the box's
    bounding sphere, so a True is certain and the view is as if the box had been traced: the box
    lies wholly beyond the sphere's centre (every ray meets the sphere at most ``dist`` along
    it), or outside the cone of the rays (half angle acos(``cos_spread``) about ``to_centre``).
    Most occluders (the other UAVs, a scene's poles and buildings) are one or the other, and
    tracing 65 rays through each is most of a camera model's frame."""
    to_box = box.p_W - p_WC
    c = math.hypot(to_box[0], to_box[1], to_box[2])
    radius = math.hypot(box.half[0], box.half[1], box.half[2])
    if c <= radius + _CULL_MARGIN:
        return False
    if c - radius > dist + _CULL_MARGIN:
        return True
    spread = math.acos(min(max(cos_spread, -1.0), 1.0))
    off = math.acos(min(max(float(to_box @ to_centre) / c, -1.0), 1.0))
    return off - math.asin(radius / c) > spread + _CULL_MARGIN


def box_image_extent(K: CameraIntrinsics, R_WC: np.ndarray, p_WC: np.ndarray, points_W: np.ndarray
                     ) -> tuple[np.ndarray | None, float]:
    """Axis-aligned image box (x0, y0, x1, y1) in px of world points, clipped to the image, and
    the fraction of the unclipped box's area that lies inside the image.

    Pixel edges are used (x0 = u - 0.5 of the leftmost point...), so a box is in the same
    coordinates as YOLO labels scaled by the image size.  Returns (None, 0.0) when any point is
    behind the camera or the box lies wholly outside the image.
    """
    p_C = (np.atleast_2d(points_W) - p_WC) @ R_WC
    if np.any(p_C[:, 2] <= 1e-3):
        return None, 0.0
    u = K.fx * p_C[:, 0] / p_C[:, 2] + K.cx
    v = K.fy * p_C[:, 1] / p_C[:, 2] + K.cy
    x0, x1, y0, y1 = u.min() + 0.5, u.max() + 0.5, v.min() + 0.5, v.max() + 0.5
    cx0, cy0 = max(x0, 0.0), max(y0, 0.0)
    cx1, cy1 = min(x1, float(K.width)), min(y1, float(K.height))
    if cx1 <= cx0 or cy1 <= cy0:
        return None, 0.0
    area = max((x1 - x0) * (y1 - y0), 1e-12)
    return np.array([cx0, cy0, cx1, cy1]), float((cx1 - cx0) * (cy1 - cy0) / area)
