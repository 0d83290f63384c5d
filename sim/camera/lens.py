"""The lens: OpenCV's distortion model, and the warp that gives MuJoCo's pinhole render that distortion.

OpenCV's model (the `calib3d` documentation's, five coefficients [k1, k2, p1, p2, k3]) maps a point of
the ideal pinhole image, in normalised coordinates (x, y) = (X / Z, Y / Z), to where the lens puts it:

    r^2 = x^2 + y^2,  radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
    x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y

MuJoCo renders an ideal pinhole image. A distorted frame is made by rendering a larger pinhole canvas
with the same focal lengths and sampling it, for every pixel of the distorted frame, at the ideal point
that the lens maps onto that pixel (the model inverted per pixel). A strong barrel lens (k1 = -0.2 on a
wide camera) folds back on itself past some radius: pixels beyond the fold see nothing and stay black,
as the dark corners of such a lens do.
"""

import functools

import cv2
import numpy as np

# The canvas grows by at most this factor on each side: a lens that needs more is not a webcam's.
MAX_CANVAS_SCALE = 3.0


def distort(points: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Normalised ideal points (n, 2) to where the lens puts them (n, 2)."""
    return np.column_stack(_distorted_xy(points[:, 0], points[:, 1], *coefficients))


def _distorted_xy(x, y, k1, k2, p1, p2, k3):
    """The model on normalised x and y: arrays (distort) or floats (a few points), the same arithmetic either way."""
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def undistort(points: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Normalised distorted points (n, 2) back to the ideal ones (n, 2), by OpenCV's fixed-point iteration
    (`cv2.undistortPoints` with its termination criteria: to 1e-12 or 40 rounds).

    It converges wherever the model does not fold (see fold_radius); past the fold the result is meaningless,
    which the caller finds by distorting it again.
    """
    if not np.any(coefficients):
        return points.copy()
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
    source = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(
        source, np.eye(3), np.asarray(coefficients, dtype=np.float64), None, None, None, criteria
    )
    return ideal.reshape(-1, 2)


def fold_radius(coefficients: np.ndarray, limit: float = 4.0) -> float:
    """The ideal radius where the radial mapping r (1 + k1 r^2 + k2 r^4 + k3 r^6) stops growing; `limit` if never."""
    k1, k2, _, _, k3 = coefficients
    r = np.linspace(0.0, limit, 4001)
    slope = 1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6
    falling = np.flatnonzero(slope <= 0)
    return float(r[falling[0]]) if len(falling) else limit


def to_ideal_pixels(pixels: np.ndarray, K: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Distorted pixels (n, 2) to the pixels (n, 2) an ideal pinhole of the same K would have seen."""
    if not np.any(coefficients):
        return pixels
    normalised = (pixels - K[:2, 2]) / [K[0, 0], K[1, 1]]
    return undistort(normalised, coefficients) * [K[0, 0], K[1, 1]] + K[:2, 2]


def to_distorted_pixels(pixels: np.ndarray, K: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Ideal pinhole pixels (n, 2) to where the lens puts them (n, 2)."""
    if not np.any(coefficients):
        return pixels
    if len(pixels) <= FEW_POINTS:
        return _distorted_few(pixels, K, coefficients)
    normalised = (pixels - K[:2, 2]) / [K[0, 0], K[1, 1]]
    return distort(normalised, coefficients) * [K[0, 0], K[1, 1]] + K[:2, 2]


# Up to this many points (a tag's corners) the lens is applied in floats: numpy's per-call cost on four points is
# most of a tracked frame's lens work (44 against 6 us), and the same arithmetic in the same order gives the same
# bits.
FEW_POINTS = 8


def _distorted_few(pixels: np.ndarray, K: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """to_distorted_pixels for a few points, in floats: distort()'s arithmetic, operation for operation."""
    model = [float(c) for c in coefficients]
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    out = []
    for u, v in np.asarray(pixels, dtype=float).tolist():
        xd, yd = _distorted_xy((u - cx) / fx, (v - cy) / fy, *model)
        out.append([xd * fx + cx, yd * fy + cy])
    return np.array(out).reshape(-1, 2)


class LensWarp:
    """The distorted frame (height, width) sampled from a pinhole canvas: `canvas_size` and `canvas_K` say what
    MuJoCo must render (the same focal lengths, a principal point moved so every visible ideal point fits)."""

    def __init__(self, K: np.ndarray, coefficients: np.ndarray, width: int, height: int) -> None:
        v, u = np.mgrid[0:height, 0:width].astype(np.float64)
        pixels = np.column_stack([u.ravel(), v.ravel()])
        normalised = (pixels - K[:2, 2]) / [K[0, 0], K[1, 1]]
        ideal = undistort(normalised, coefficients)
        back = distort(ideal, coefficients)
        radius = np.hypot(ideal[:, 0], ideal[:, 1])
        valid = (np.abs(back - normalised).max(axis=1) * K[0, 0] < 1e-3) & (radius < fold_radius(coefficients))
        ideal_px = ideal * [K[0, 0], K[1, 1]] + K[:2, 2]
        if not valid.any():
            raise ValueError("the lens maps no pixel of the image to a point it can see")
        lo = np.floor(ideal_px[valid].min(axis=0)) - 2
        hi = np.ceil(ideal_px[valid].max(axis=0)) + 2
        # Never smaller than the frame itself, never past MAX_CANVAS_SCALE of it.
        frame = np.array([width, height], dtype=float)
        lo = np.maximum(np.minimum(lo, 0.0), -(MAX_CANVAS_SCALE - 1) / 2 * frame)
        hi = np.minimum(np.maximum(hi, frame - 1), frame - 1 + (MAX_CANVAS_SCALE - 1) / 2 * frame)
        self.canvas_size = (int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1)
        self.canvas_K = K.copy()
        self.canvas_K[:2, 2] -= lo
        source = np.where(valid[:, None], ideal_px - lo, -10.0).astype(np.float32)
        self.map_x = np.ascontiguousarray(source[:, 0].reshape(height, width))
        self.map_y = np.ascontiguousarray(source[:, 1].reshape(height, width))
        for shared in (self.map_x, self.map_y, self.canvas_K):  # one warp serves every camera of the lens
            shared.flags.writeable = False
        self.visible = float(valid.mean())

    def apply(self, canvas: np.ndarray) -> np.ndarray:
        """The distorted frame from a canvas render (canvas_size[1], canvas_size[0], ...)."""
        return cv2.remap(canvas, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def lens_warp(K: np.ndarray, coefficients: np.ndarray, width: int, height: int) -> LensWarp:
    """The warp of a lens (read-only once made), made once per lens and image size in a process: it inverts the
    model at every pixel (0.2 s at 640 x 480), and building a world and its camera both need it."""
    key = (tuple(np.asarray(K, dtype=float).ravel()), tuple(np.asarray(coefficients, dtype=float)), width, height)
    return _lens_warp(key)


@functools.lru_cache(maxsize=4)
def _lens_warp(key: tuple) -> LensWarp:
    K, coefficients, width, height = key
    return LensWarp(np.array(K).reshape(3, 3), np.array(coefficients), width, height)


def canvas_for(K: np.ndarray, coefficients: np.ndarray, width: int, height: int) -> tuple[int, int]:
    """(width, height) of the pinhole canvas a lens needs: the frame's own size without distortion."""
    if not np.any(coefficients):
        return width, height
    return lens_warp(K, coefficients, width, height).canvas_size
