"""A tag's corners from its marker's four edges: each side's grey profile sampled across the edge, its sub-pixel
crossing found, a line fitted through each side's crossings in the ideal pinhole image, and the lines intersected.
The pattern fit's second start where it gives up from aruco's corners (sim/camera/detector.py), and the corners
themselves with detector.pattern_fit = false."""

import math

import cv2
import numpy as np

from sim.camera.pinhole import PinholeModel

# The edge fit's crop reaches this far (px) past its profiles, for their bilinear samples.
EDGE_CROP_PX = 2
# Each corner's successor and predecessor round the marker.
NEXT_CORNER, PREVIOUS_CORNER = [1, 2, 3, 0], [3, 0, 1, 2]
# The share of each side left out at either end of the edge fit (measured best of 0.03 / 0.06 / 0.12 on
# the camera bench: 0.12 costs read noise 8 %, 0.03 lets the corners in).
SIDE_MARGIN = 0.06
# What an edge's profile must show, as shares of the tag's own contrast (from the crop's darkest and brightest
# few per cent: the marker's black and the plate's white), so a dim, vignetted or under-exposed frame reads as
# a bright one: a profile spans MIN_CONTRAST of it; a strict one (tracking) starts below DARK, ends above BRIGHT.
MIN_CONTRAST, DARK, BRIGHT = 0.16, 0.35, 0.67
# Edges blurred past this sigma (px) are found at their steepest point (below it, by their gradient's centroid).
BLURRED_SIGMA_PX = 0.75
# The gradient's centroid is taken within this distance (px) of the half-way crossing.
CENTROID_REACH_PX = 1.5


class EdgeFit:
    """The edge fit of one camera, its sampling fixed by the detector's config."""

    def __init__(self, pinhole: PinholeModel, samples: int, reach_px: float) -> None:
        """samples: per side (detector.edge_samples); reach_px: how far across each edge to look."""
        self.pinhole = pinhole
        self.reach_px = reach_px
        # Along each side but its last SIDE_MARGIN at either end, where the corners round the edge off, and across
        # it in quarter pixels.
        self._along = np.linspace(SIDE_MARGIN, 1 - SIDE_MARGIN, samples)
        self._across = np.arange(-reach_px, reach_px + 1e-9, 0.25)

    def refine(self, gray: np.ndarray, corners: np.ndarray, strict: bool = False) -> np.ndarray | None:
        """Corners re-estimated as intersections of lines fitted to each side's sub-pixel edge (4, 2).

        Along each side of the marker's black square, the grey profile across the edge (black inside,
        white quiet zone outside) is sampled bilinearly; its edge point is the centroid of its gradient, or,
        once the blur is wide enough for the neighbouring cells to lean on it, its steepest point. A line
        through each side's points, in the ideal pinhole image, intersected with its neighbours, gives the
        corners. strict (tracking without a decode): every profile must run from the marker's black to the
        quiet zone's white (relative to the tag's own levels), on 3/4 of each side's samples, or None.
        """
        # The four corners' geometry in floats (numpy's per-call cost outweighs the arithmetic of four points).
        xs, ys = corners.T.tolist()
        cx, cy = sum(xs) / len(xs), sum(ys) / len(ys)
        # Work on a float crop just around the tag: remap needs float input for sub-grey-level profiles.
        reach = self.reach_px + EDGE_CROP_PX
        left, top, right, bottom = min(xs) - reach, min(ys) - reach, max(xs) + reach, max(ys) + reach
        x0, y0 = max(math.floor(left), 0), max(math.floor(top), 0)
        patch = gray[y0 : math.ceil(bottom) + 1, x0 : math.ceil(right) + 1].astype(np.float32)
        t, offsets = self._along, self._across
        sides, normals = [], []
        for i, j in enumerate(NEXT_CORNER):
            sx, sy = xs[j] - xs[i], ys[j] - ys[i]
            length = math.sqrt(sx * sx + sy * sy)
            nx, ny = sy / length, -(sx / length)  # the side's unit direction turned a quarter clockwise
            if nx * (xs[i] + 0.5 * sx - cx) + ny * (ys[i] + 0.5 * sy - cy) < 0:  # outward, away from the centre
                nx, ny = -nx, -ny
            sides.append((sx, sy))
            normals.append((nx, ny))
        side, normal = np.array(sides), np.array(normals)
        base = corners[:, None, :] + t[None, :, None] * side[:, None, :]  # (4, samples, 2)
        # Sample points across each edge, split in x and y for remap: (4 samples, offsets) each.
        n = base.shape[0] * base.shape[1]
        map_x = (base[:, :, 0, None] - x0 + offsets * normal[:, 0, None, None]).reshape(n, -1).astype(np.float32)
        map_y = (base[:, :, 1, None] - y0 + offsets * normal[:, 1, None, None]).reshape(n, -1).astype(np.float32)
        profile = cv2.remap(patch, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        levels = _levels(patch)
        gradient = profile[:, 1:] - profile[:, :-1]
        extremes = profile.min(axis=1), profile.max(axis=1)  # each profile's (lowest, highest)
        blurred = _blur_sigma_px(extremes, gradient, offsets) > BLURRED_SIGMA_PX
        locate = _steepest if blurred else _gradient_centroid
        crossing = locate(profile, extremes, gradient, offsets, levels, strict).reshape(4, -1)
        found = np.isfinite(crossing)
        if strict and (found.sum(axis=1) < 0.75 * len(t)).any():
            return None
        # The sides are straight in the ideal pinhole image: lines are fitted there, the corners put back.
        edges = base + crossing[..., None] * normal[:, None, :]
        edges = self.pinhole.ideal(edges.reshape(-1, 2)).reshape(edges.shape)
        return self.pinhole.distorted(_corners_of_lines(*_fit_lines(edges, found)))


def _levels(patch: np.ndarray) -> tuple[float, float]:
    """(black, white) of the tag's crop: its 5th and 95th percentiles (np.percentile's linear interpolation,
    from a partial sort)."""
    values = patch.ravel()
    n = values.size
    ranks = [0.05 * (n - 1), 0.95 * (n - 1)]
    below = [int(math.floor(rank)) for rank in ranks]
    kth = sorted({k for low in below for k in (low, min(low + 1, n - 1))})
    ordered = np.partition(values, kth)
    black, white = (
        _lerp(float(ordered[low]), float(ordered[min(low + 1, n - 1)]), rank - low) for low, rank in zip(below, ranks)
    )
    return black, white


def _lerp(a: float, b: float, t: float) -> float:
    """a + (b - a) t as numpy's percentile computes it (from the nearer end, so t = 1 gives b exactly)."""
    return b - (b - a) * (1 - t) if t >= 0.5 else a + (b - a) * t


def _half_way(
    profile: np.ndarray,
    extremes: tuple[np.ndarray, np.ndarray],
    offsets: np.ndarray,
    levels: tuple[float, float],
    strict: bool = False,
) -> np.ndarray:
    """Offset (n,) where each profile (n, m), dark to bright, first crosses half-way between its extremes (their
    (lowest, highest), (n,) each); NaN if none."""
    black, white = levels
    contrast = max(white - black, 1e-6)
    lo, hi = extremes[0][:, None], extremes[1][:, None]
    level = 0.5 * (lo + hi)
    above = profile >= level
    k = np.argmax(above, axis=1)
    valid = (k > 0) & ((hi - lo)[:, 0] > MIN_CONTRAST * contrast)
    if strict:
        valid &= (
            (lo[:, 0] < black + DARK * contrast)
            & (hi[:, 0] > black + BRIGHT * contrast)
            & (profile[:, 0] < level[:, 0])
            & (profile[:, -1] > level[:, 0])
        )
    k = np.maximum(k, 1)  # argmax is never past the last column
    rows = np.arange(len(profile))
    p0, p1 = profile[rows, k - 1], profile[rows, k]
    frac = (level[:, 0] - p0) / np.where(p1 != p0, p1 - p0, 1.0)
    crossing = offsets[k - 1] + frac * (offsets[1] - offsets[0])
    return np.where(valid, crossing, np.nan)


def _gradient_centroid(
    profile: np.ndarray,
    extremes: tuple[np.ndarray, np.ndarray],
    gradient: np.ndarray,
    offsets: np.ndarray,
    levels: tuple[float, float],
    strict: bool = False,
) -> np.ndarray:
    """Offset (n,) of each edge as the centroid of its rising gradient within CENTROID_REACH_PX of the half-way
    crossing, re-centred twice: the profile's own extremes, which set the half-way level, are pulled by the cells
    and the plate's rim on either side; the gradient's centroid much less."""
    centre = _half_way(profile, extremes, offsets, levels, strict)
    gradient = np.maximum(gradient, 0.0)
    middles = 0.5 * (offsets[1:] + offsets[:-1])
    for _ in range(3):
        weight = np.where(np.abs(middles - centre[:, None]) <= CENTROID_REACH_PX, gradient, 0.0)
        total = weight.sum(axis=1)
        centre = (weight @ middles) / np.where(total > 0, total, np.nan)  # NaN where nothing rises
    return centre


def _steepest(
    profile: np.ndarray,
    extremes: tuple[np.ndarray, np.ndarray],
    gradient: np.ndarray,
    offsets: np.ndarray,
    levels: tuple[float, float],
    strict: bool = False,
) -> np.ndarray:
    """Offset (n,) of each profile's steepest rise, to sub-sample by a parabola through the gradient's peak: on a
    defocused edge the neighbouring cells' falling edges overlap its gradient's tails, not its peak."""
    half = _half_way(profile, extremes, offsets, levels, strict)
    k = np.minimum(np.maximum(np.argmax(gradient, axis=1), 1), gradient.shape[1] - 2)
    rows = np.arange(len(profile))
    g0, g1, g2 = gradient[rows, k - 1], gradient[rows, k], gradient[rows, k + 1]
    denominator = g0 - 2 * g1 + g2
    shift = np.where(denominator < 0, 0.5 * (g0 - g2) / np.where(denominator < 0, denominator, -1.0), 0.0)
    peak = offsets[0] + (k + 0.5 + np.minimum(np.maximum(shift, -0.5), 0.5)) * (offsets[1] - offsets[0])
    return np.where(np.isfinite(half), peak, np.nan)


def _blur_sigma_px(extremes: tuple[np.ndarray, np.ndarray], gradient: np.ndarray, offsets: np.ndarray) -> float:
    """The edges' blur (px, median over the profiles, from their (lowest, highest) values): a Gaussian-blurred
    step of height h rises at most h / (sigma sqrt(2 pi)) per pixel."""
    height = extremes[1] - extremes[0]
    steepest = gradient.max(axis=1) / (offsets[1] - offsets[0])  # per pixel
    ok = steepest > 0
    return _median(height[ok] / (steepest[ok] * math.sqrt(2 * math.pi))) if ok.any() else 0.0


def _median(values: np.ndarray) -> float:
    """np.median of a 1-D array, from a partial sort."""
    n = len(values)
    middle = n // 2
    if n % 2:
        return float(np.partition(values, middle)[middle])
    low, high = np.partition(values, [middle - 1, middle])[middle - 1 : middle + 1].tolist()
    return 0.5 * (low + high)


def _fit_lines(points: np.ndarray, found: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total-least-squares lines through each side's points (4, n, 2), those where `found` (4, n): (a point on
    each (4, 2), its unit direction (4, 2)), each the major axis of its side's scatter."""
    weight = found.astype(float)
    points = np.where(found[..., None], points, 0.0)
    centre = np.einsum("ijk,ij->ik", points, weight) / weight.sum(axis=1)[:, None]
    d = (points - centre[:, None, :]) * weight[..., None]
    dx, dy = d[..., 0], d[..., 1]
    sxx, syy, sxy = (dx * dx).sum(axis=1), (dy * dy).sum(axis=1), (dx * dy).sum(axis=1)
    angles = [0.5 * math.atan2(2 * c, a - b) for a, b, c in zip(sxx.tolist(), syy.tolist(), sxy.tolist())]
    return centre, np.array([[math.cos(angle), math.sin(angle)] for angle in angles])


def _corners_of_lines(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Corner i (4, 2) where side i - 1's line meets side i's, for lines through points (4, 2) along directions
    (in floats: four intersections cost less so than as numpy calls)."""
    lines = list(zip(points.tolist(), directions.tolist()))
    corners = []
    for ((px, py), (ux, uy)), ((qx, qy), (vx, vy)) in zip([lines[i] for i in PREVIOUS_CORNER], lines):
        along = ((qx - px) * vy - (qy - py) * vx) / (ux * vy - uy * vx)
        corners.append([px + along * ux, py + along * uy])
    return np.array(corners)
