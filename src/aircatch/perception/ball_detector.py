"""Red-ball detector by colour and shape (the paper's "shape and color" segmentation, Sec. II).

Pipeline: an HSV threshold for red (both ends of the hue circle) on a downscaled copy finds
candidate blobs cheaply; each candidate is re-segmented at full resolution inside a small window
and a circle is fitted to its outline.  The fit is robust to what hides part of a ball: outline
points on the image (or region-of-interest) border are left out, and points that lie well inside
the circle are rejected as occlusion edges (an occluder only ever removes ball pixels, so the true
outline is the outermost one).  Fragments of one ball split by a rod in front of it are merged
when their circles agree.  A blob is a ball when the fitted circle is supported by its outline
along most of its visible arc (coverage) and is filled by red pixels (fill ratio); boxes and roofs
fail one or both.  Only the image's (or region of interest's) own border hides part of a ball: a
blob that runs out of its full-resolution window through a side inside the image is larger than
the candidate that made the window (a roof or a box next to a ball), so it is not judged there.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from aircatch.errors import FrameError
from aircatch.messages import BallDetection

# Outline points traced through the centres of the outermost mask pixels lie on average half a
# pixel inside the edge where the mask changes; the fitted radius is corrected by this much.
_OUTLINE_INSET_PX = 0.5


@dataclass(frozen=True)
class BallDetectorParams:
    """Thresholds of the detector.  Hue is OpenCV's 0-179 scale, saturation and value 0-255.

    Red straddles hue 0, so two bands are kept: [0, hue_low_max] and [hue_high_min, 179].
    """

    hue_low_max: int = 10
    hue_high_min: int = 170
    # High enough to reject brown ground and sand (S about 0.3-0.5), low enough for the shaded
    # limb and the specular rim of a red ball.
    sat_min: int = 120
    val_min: int = 40
    # Candidates are searched on an image downscaled by this integer factor (speed).
    search_scale: int = 2
    min_diameter_px: float = 4.0
    max_diameter_px: float = 600.0
    # Fraction of the visible arc that outline points must support, and fraction of the circle
    # (inside the image) that red pixels must fill.  A square reaches about 0.5 and 0.64.
    min_coverage: float = 0.7
    min_fill: float = 0.75
    # ... and their product, the score: a ball behind a rod scores about 0.85, a small red square
    # that passes both thresholds about 0.6-0.75.
    min_score: float = 0.75
    # A circle is judged only if at least this fraction of its circumference is inside the image.
    min_visible_arc: float = 0.3
    # Outline points more than this fraction of the radius (at least 1 px) inside the circle are
    # taken as occlusion edges.  It must exceed the off-axis elongation of a sphere's image: its
    # semi-axes depart from their mean by up to 9 % in the corners of a 640x480, fy 605 px view.
    inside_tol: float = 0.1
    max_candidates: int = 16
    # Polygon test (strict pass): the outline's radial residual that neither the circle nor an
    # ellipse explains (left after removing the mean and the first two harmonics of r(angle))
    # may be at most max_outline_rms_px + max_outline_rms_rel * radius.  A ball leaves the pixel
    # grid's quantisation, about 0.3 px at any size (0.5 px with noise and blur); a red box seen
    # corner-on has a hexagonal outline that leaves about 5 % of its radius.
    max_outline_rms_px: float = 0.45
    max_outline_rms_rel: float = 0.02
    # Floor of the reported 1-sigma centre and diameter uncertainty (px).
    sigma_floor_px: float = 0.25


@dataclass(frozen=True)
class _Circle:
    cx: float  # px, in the mask's own coordinates
    cy: float
    radius: float  # px, outline radius corrected to the mask edge
    score: float
    border_cut: bool
    sigma_c: float  # px, 1-sigma of each centre coordinate from the fit alone
    sigma_r: float  # px


def check_frame(image: object) -> np.ndarray:
    """Return ``image`` as a C-contiguous (H, W, 3) uint8 array or raise FrameError."""
    if image is None:
        raise FrameError("frame is None")
    if not isinstance(image, np.ndarray):
        raise FrameError(f"frame must be a numpy array, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise FrameError(f"frame must be (H, W, 3) RGB, got shape {image.shape}")
    if image.size == 0:
        raise FrameError(f"frame is empty: shape {image.shape}")
    if image.dtype != np.uint8:
        nan = np.issubdtype(image.dtype, np.floating) and bool(np.isnan(image).any())
        raise FrameError(f"frame must be uint8 RGB, got {image.dtype}" + (" holding NaN" if nan else ""))
    return np.ascontiguousarray(image)


class BallDetector:
    """Finds red balls in RGB frames.  Stateless apart from its parameters.

    Parameters
    ----------
    params : BallDetectorParams
    """

    def __init__(self, params: BallDetectorParams | None = None) -> None:
        self.params = params or BallDetectorParams()
        self._k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))

    def detect(self, image: np.ndarray, t: float = 0.0,
               roi: tuple[int, int, int, int] | None = None) -> list[BallDetection]:
        """Balls in ``image``, best score first.

        Parameters
        ----------
        image : (H, W, 3) uint8 ndarray, RGB.
        t : time stamp of the image (s), copied into the detections.
        roi : optional (x, y, w, h) in px; only this window is searched and its edges count as
            the image border.  Parts outside the image are ignored.

        Returns
        -------
        list of BallDetection in full-image pixel coordinates.
        """
        img = check_frame(image)
        x0, y0, area = self._search_area(img, roi)
        if area is None:
            return []
        found: list[_Circle] = []
        H, W = area.shape[:2]
        for box in self._candidates(area):
            bx, by, bw, bh = box
            mask = self._mask(area[by:by + bh, bx:bx + bw], True, bw >= 12 and bh >= 12)
            borders = (bx == 0, by == 0, bx + bw == W, by + bh == H)
            for c in _circles(mask, self.params, strict=True, borders=borders):
                found.append(_shift(c, bx, by))
        return [self._detection(c, t, x0, y0) for c in _suppress(found)]

    def _search_area(self, img: np.ndarray, roi: tuple[int, int, int, int] | None
                     ) -> tuple[int, int, np.ndarray | None]:
        if roi is None:
            return 0, 0, img
        x, y, w, h = (int(round(a)) for a in roi)
        if w <= 0 or h <= 0:
            raise ValueError(f"roi must have a positive width and height, got {roi}")
        xa, ya = max(x, 0), max(y, 0)
        xb, yb = min(x + w, img.shape[1]), min(y + h, img.shape[0])
        if xb - xa < 2 or yb - ya < 2:
            return xa, ya, None
        return xa, ya, img[ya:yb, xa:xb]

    def _mask(self, rgb: np.ndarray, close: bool, open_: bool) -> np.ndarray:
        p = self.params
        # Converting the RGB frame as if it were BGR swaps red and blue, which maps hue h to
        # 120 - h (mod 180): both red bands, [0, hue_low_max] and [hue_high_min, 179], become the
        # single band [120 - hue_low_max, 300 - hue_high_min] around blue, so one inRange does.
        hsv = cv2.cvtColor(rgb, cv2.COLOR_BGR2HSV)
        mask = cv2.inRange(hsv, (120 - p.hue_low_max, p.sat_min, p.val_min), (300 - p.hue_high_min, 255, 255))
        # Close fills pixel-sized holes from noise and the thinnest occluders; open (only on
        # windows big enough not to erase a small ball) removes speckle and hair-thin red lines.
        # Neither on the downscaled search image, where closing would join a ball to a red
        # object a few pixels away.
        if close:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._k3)
        if open_:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._k3)
        return mask

    def _candidates(self, area: np.ndarray) -> list[tuple[int, int, int, int]]:
        """Full-resolution windows (x, y, w, h) around the circles of the downscaled mask."""
        p = self.params
        h, w = area.shape[:2]
        s = p.search_scale if min(h, w) >= 32 * p.search_scale else 1
        small = area if s == 1 else cv2.resize(area, (w // s, h // s), interpolation=cv2.INTER_AREA)
        sx, sy = w / small.shape[1], h / small.shape[0]
        circles = _circles(self._mask(small, False, False), p, strict=False, scale=s)
        boxes = []
        for c in sorted(circles, key=lambda c: -c.score)[:p.max_candidates]:
            # The small-scale circle is coarse: leave room for its error and the morphology.
            r = (c.radius + 2.0) * max(sx, sy) + max(3.0, 0.2 * c.radius * s)
            ucx, ucy = (c.cx + 0.5) * sx - 0.5, (c.cy + 0.5) * sy - 0.5
            xa, ya = max(int(ucx - r), 0), max(int(ucy - r), 0)
            xb, yb = min(int(np.ceil(ucx + r)) + 1, w), min(int(np.ceil(ucy + r)) + 1, h)
            if xb - xa >= 3 and yb - ya >= 3:
                boxes.append((xa, ya, xb - xa, yb - ya))
        return _merge_boxes(boxes)

    def _detection(self, c: _Circle, t: float, x0: int, y0: int) -> BallDetection:
        floor = self.params.sigma_floor_px
        sc = float(np.hypot(floor, c.sigma_c))
        return BallDetection(
            t=t, u=c.cx + x0, v=c.cy + y0, diameter_px=2.0 * c.radius, score=c.score,
            border_cut=c.border_cut, cov_uv=np.eye(2) * sc * sc,
            diameter_sigma_px=2.0 * float(np.hypot(floor, c.sigma_r)))


def _circles(mask: np.ndarray, p: BallDetectorParams, strict: bool, scale: int = 1,
             borders: tuple[bool, bool, bool, bool] = (True, True, True, True)) -> list[_Circle]:
    """Ball-like circles of a binary mask.  ``strict=False`` is the candidate pass on a
    downscaled mask: blobs too small to judge pass, and the thresholds are relaxed.  ``borders``
    tells which sides of the mask (left, top, right, bottom) are the image's border; a blob that
    touches another side goes on outside the mask and is skipped."""
    h, w = mask.shape
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    d_min, d_max = p.min_diameter_px / scale, p.max_diameter_px / scale
    frags = []
    for cnt in contours:
        pts = cnt[:, 0, :]
        bw, bh = np.ptp(pts, axis=0) + 1
        if max(bw, bh) < 0.5 * d_min or min(bw, bh) > d_max:
            continue
        sides = (pts[:, 0] == 0, pts[:, 1] == 0, pts[:, 0] == w - 1, pts[:, 1] == h - 1)
        if any(not b and s.any() for b, s in zip(borders, sides)):
            continue
        on_edge = sides[0] | sides[1] | sides[2] | sides[3]
        frags.append((cnt, pts[~on_edge].astype(np.float64), bool(on_edge.any())))
    fits = [_robust_fit(f[1], p.inside_tol, strict) if len(f[1]) >= 6 else None for f in frags]
    out = []
    for group in _group(fits):
        cnts = [frags[i][0] for i in group]
        pts = np.concatenate([frags[i][1] for i in group])
        cut = any(frags[i][2] for i in group)
        if len(pts) < 6:
            if not strict:  # too small to judge at this scale: let the full-resolution pass decide
                (cx, cy), r = cv2.minEnclosingCircle(np.concatenate(cnts))
                out.append(_Circle(cx, cy, r + _OUTLINE_INSET_PX, 0.0, cut, 0.0, 0.0))
            continue
        fit = fits[group[0]] if len(group) == 1 else _robust_fit(pts, p.inside_tol, strict)
        if fit is None:
            continue
        c = _judge(mask, cnts, pts, fit, cut, p, relaxed=not strict)
        if c is not None and d_min <= 2 * c.radius <= d_max:
            out.append(c)
    return out


def _group(fits: list) -> list[list[int]]:
    """Indices of fragments whose circles agree: one ball cut in pieces by a rod in front."""
    parent = list(range(len(fits)))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i, a in enumerate(fits):
        for j in range(i + 1, len(fits)):
            b = fits[j]
            if a is None or b is None:
                continue
            r = max(a[2], b[2])
            if np.hypot(a[0] - b[0], a[1] - b[1]) < 0.2 * r and abs(a[2] - b[2]) < 0.2 * r:
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(len(fits)):
        groups.setdefault(root(i), []).append(i)
    return list(groups.values())


def _kasa(pts: np.ndarray) -> tuple[float, float, float]:
    """Algebraic least-squares circle (Kasa): x^2 + y^2 = 2 a x + 2 b y + c, R^2 = c + a^2 + b^2.
    Written with 2x2 normal equations: numpy's lstsq costs more in overhead than this arithmetic."""
    m = pts.sum(axis=0) / len(pts)
    x, y = (pts - m).T
    z = x * x + y * y
    sxx, sxy, syy = x @ x, x @ y, y @ y
    det = sxx * syy - sxy * sxy
    if det <= 1e-9:
        return float(m[0]), float(m[1]), 0.0
    sxz, syz = x @ z, y @ z
    a = 0.5 * (syy * sxz - sxy * syz) / det
    b = 0.5 * (sxx * syz - sxy * sxz) / det
    r = np.sqrt(max(z.sum() / len(z) + a * a + b * b, 0.0))
    return float(a + m[0]), float(b + m[1]), float(r)


def _geometric(pts: np.ndarray, cx: float, cy: float, r: float) -> tuple[float, float, float]:
    """Gauss-Newton on the geometric distance, from an algebraic start: the algebraic fit alone
    shrinks circles fitted to short arcs.  Two steps: it converges quadratically from there."""
    x, y = pts[:, 0], pts[:, 1]
    for _ in range(2):
        dx, dy = x - cx, y - cy
        rho = np.maximum(np.hypot(dx, dy), 1e-9)
        J = np.stack([dx / rho, dy / rho, np.ones_like(rho)])
        # (J J') step = J e,  e = rho - r: the residual each point would lose
        JJ = J @ J.T
        if abs(np.linalg.det(JJ)) < 1e-9:
            break
        step = np.linalg.solve(JJ, J @ (rho - r))
        cx, cy, r = cx + step[0], cy + step[1], r + step[2]
    return float(cx), float(cy), float(abs(r))


def _robust_fit(pts: np.ndarray, inside_tol: float, geometric: bool = True
                ) -> tuple[float, float, float, np.ndarray] | None:
    """Circle (cx, cy, r) fitted to the outermost outline, and the residuals of all points.
    ``geometric=False`` stops at the algebraic fit (enough to find candidates).  None when too
    few points are left or the outline is mostly inside its own circle (not a ball)."""
    n = len(pts)
    x, y = pts[:, 0], pts[:, 1]
    sel = np.ones(n, bool)
    n_sel = n
    for _ in range(8):
        cx, cy, r = _kasa(pts[sel])
        res = np.hypot(x - cx, y - cy) - r
        # Only points inside are dropped: occlusion and border chords are always inside the
        # ball's outline, so a point outside is real outline that an early fit missed.
        new = res > -max(1.0, inside_tol * r)
        n_new = int(np.count_nonzero(new))
        # A half ball (cut by a rod) still has 60 % of its outline on the arc; what keeps less
        # than 30 % is a polygon whose fit is creeping towards its corners.
        if n_new < max(6, 0.3 * n):
            return None
        if n_new == n_sel and np.array_equal(new, sel):
            break
        sel, n_sel = new, n_new
    if geometric:
        cx, cy, r = _geometric(pts[sel], cx, cy, r)
        res = np.hypot(x - cx, y - cy) - r
    return cx, cy, r, res


# Unit vectors to the middles of the angular bins, per bin count.
_BINS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _judge(mask: np.ndarray, cnts: list, pts: np.ndarray, fit: tuple, cut: bool,
           p: BallDetectorParams, relaxed: bool) -> _Circle | None:
    """The circle with its score, or None when it fails a threshold.  ``relaxed`` lowers the
    thresholds for the coarse candidate pass, where small balls are only a few pixels across."""
    slack = 0.1 if relaxed else 0.0
    cx, cy, r, res = fit
    h, w = mask.shape
    inl = np.abs(res) <= max(1.0, p.inside_tol * r)
    n_bins = int(np.clip(2 * np.pi * r / 3, 8, 72))
    if n_bins not in _BINS:
        mid = (np.arange(n_bins) + 0.5) / n_bins * 2 * np.pi - np.pi
        _BINS[n_bins] = (np.cos(mid), np.sin(mid))
    cos, sin = _BINS[n_bins]
    q = pts[inl]
    ang = np.arctan2(q[:, 1] - cy, q[:, 0] - cx)
    hit = np.bincount(((ang + np.pi) * (n_bins / (2 * np.pi))).astype(np.intp) % n_bins,
                      minlength=n_bins) > 0
    bx, by = cx + r * cos, cy + r * sin
    # The outline can only be seen one pixel in from the mask edge (edge points were dropped).
    vis = (bx >= 1) & (by >= 1) & (bx <= w - 2) & (by <= h - 2)
    n_vis = int(np.count_nonzero(vis))
    coverage = float(np.count_nonzero(hit & vis) / max(n_vis, 1))
    if n_vis < p.min_visible_arc * n_bins or coverage < p.min_coverage - slack:
        return None
    radius = r + _OUTLINE_INSET_PX
    fill = _fill_ratio(mask.shape, cnts, cx, cy, radius)
    if fill < p.min_fill - slack or (not relaxed and coverage * fill < p.min_score):
        return None
    if not relaxed and len(q) >= 16 and _polygonal(ang, res[inl], r, p):
        return None
    n = max(len(q), 1)
    rms = float(np.sqrt(np.mean(res[inl] ** 2))) if len(q) else radius
    visible = max(n_vis / n_bins, 1e-3)
    # Centre and radius of an n-point fit scale as rms / sqrt(n); a partial arc constrains them
    # less, hence the division by the visible fraction.
    return _Circle(cx, cy, radius, coverage * fill, cut,
                   float(np.sqrt(2.0 / n) * rms / visible), float(np.sqrt(1.0 / n) * rms / visible))


def _polygonal(ang: np.ndarray, res: np.ndarray, r: float, p: BallDetectorParams) -> bool:
    """Is an outline with radial residuals ``res`` (px) at angles ``ang`` (rad) about its circle a
    polygon rather than the image of a sphere (a circle or an ellipse)?"""
    # res = a0 + a1 cos + b1 sin + a2 cos 2 + b2 sin 2 + e: an offset circle and an ellipse.  The
    # ellipse's amplitude is bounded by a sphere's elongation (inside_tol * r, see there): on the
    # short arc of a blob cut by the image border, five free terms bend to follow the straight
    # sides and corners of a box or a roof, which is how those passed as balls.
    basis = np.stack([np.ones_like(ang), np.cos(ang), np.sin(ang), np.cos(2 * ang), np.sin(2 * ang)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, res, rcond=None)
    bound = p.inside_tol * r
    if np.hypot(coef[3], coef[4]) > bound:
        # The constrained optimum lies on the bound: scan the ellipse's orientation there and fit
        # the circle terms to what it leaves.
        phi = np.linspace(0.0, np.pi, 36, endpoint=False)
        ell = bound * (np.cos(phi)[:, None] * basis[:, 3] + np.sin(phi)[:, None] * basis[:, 4])
        rest = res[None, :] - ell
        c, *_ = np.linalg.lstsq(basis[:, :3], rest.T, rcond=None)
        e = rest - (basis[:, :3] @ c).T
        return float(np.sqrt(np.min(np.mean(e * e, axis=1)))) > p.max_outline_rms_px + p.max_outline_rms_rel * r
    e = res - basis @ coef
    return float(np.sqrt(np.mean(e * e))) > p.max_outline_rms_px + p.max_outline_rms_rel * r


def _fill_ratio(shape: tuple[int, int], cnts: list, cx: float, cy: float, radius: float) -> float:
    """Fraction of the circle's pixels inside the mask window that the filled outlines cover."""
    h, w = shape
    xa, ya = max(int(cx - radius) - 1, 0), max(int(cy - radius) - 1, 0)
    xb, yb = min(int(cx + radius) + 2, w), min(int(cy + radius) + 2, h)
    if xb <= xa or yb <= ya:
        return 0.0
    blob = np.zeros((yb - ya, xb - xa), np.uint8)
    # Filled outlines rather than the raw mask, so a specular highlight does not count as a hole.
    cv2.drawContours(blob, cnts, -1, 255, cv2.FILLED, offset=(-xa, -ya))
    # Pixels whose centre is inside the circle: the same rule that makes a pixel part of the mask
    # (cv2.circle fills its outline pixels too, which inflates small discs by a third).
    yy = (np.arange(ya, yb) - cy)[:, None]
    xx = np.arange(xa, xb) - cx
    disc = xx * xx + yy * yy <= radius * radius
    n = int(disc.sum())
    return float(np.count_nonzero(blob[disc])) / n if n else 0.0


def _shift(c: _Circle, dx: int, dy: int) -> _Circle:
    return replace(c, cx=c.cx + dx, cy=c.cy + dy)


def _merge_boxes(boxes: list[tuple[int, int, int, int]]) -> list[tuple[int, int, int, int]]:
    """Union of overlapping windows, so that no ball is segmented twice or cut by a window."""
    boxes = list(boxes)
    merged = True
    while merged:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                ax, ay, aw, ah = boxes[i]
                bx, by, bw, bh = boxes[j]
                if ax < bx + bw and bx < ax + aw and ay < by + bh and by < ay + ah:
                    x, y = min(ax, bx), min(ay, by)
                    boxes[i] = (x, y, max(ax + aw, bx + bw) - x, max(ay + ah, by + bh) - y)
                    del boxes[j]
                    merged = True
                    break
            if merged:
                break
    return boxes


def _suppress(circles: list[_Circle]) -> list[_Circle]:
    """Best-first, dropping circles whose centre lies inside a better one's."""
    kept: list[_Circle] = []
    for c in sorted(circles, key=lambda c: -c.score):
        if all(np.hypot(c.cx - k.cx, c.cy - k.cy) > 0.5 * max(c.radius, k.radius) for k in kept):
            kept.append(c)
    return kept
