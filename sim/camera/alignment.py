"""The tag's corners from its whole pattern: the known marker, blurred by a fitted point-spread, aligned to the frame.

Once the marker is decoded its every cell is known, so the frame round it can be predicted: the plate's pattern
mapped by a homography (tag cells to the ideal pinhole image), blurred by a Gaussian of `sigma` pixels, its black
and white levels free. Gauss-Newton on the homography, the blur and the levels fits that prediction to the pixels
inside the plate (never the floor or the chassis round it, which the model does not know). The corners are where
the fitted homography puts the marker's own. A blurred edge leans on its neighbouring cells' edges; here they are
part of the model, so blur and defocus no longer pull the corners (the paper's chain, given its true calibration:
a mean lateral error of 0.007 mm over a run, against the edge fit's 0.31 mm), and the fit degrades smoothly as the
blur grows (worst-corner RMS 0.011, 0.036, 0.066 px under 0, 0.75 and 1.5 px of defocus at 640 x 480).
"""

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from sim.camera.pinhole import PinholeModel
from sim.camera.tag import MARKER_CELLS, TagConfig, tag_image

# The template canvas reaches this many cells past the plate's rim on each side (its blur's room).
CANVAS_RIM_CELLS = 1
# The fit reads the plate out to this many cells short of its rim, or RIM_BLUR_SIGMAS of the blur if more: blur
# spreads the rim's step (and the floor past it, which the model does not know) inward. 0.3 cells measured best of
# 0.3 / 0.4 / 0.6 on sharp frames; under 1.5 px of defocus it left the fit's answer 0.07 px apart from two starts,
# two sigmas 0.02 (1, 1.5, 2 sigmas: defocus 1 px 0.033, 0.031, 0.025 mm on the camera bench's frames).
RIM_MARGIN_CELLS, RIM_BLUR_SIGMAS = 0.3, 2.0
# The pixels are chosen again when the blur fitted asks a margin this much (cells) wider than they were chosen by.
MARGIN_SLACK_CELLS = 0.05
# And again when the corners moved further than this (px) from where the pixels were chosen (aruco's corners, a
# decode's start, are 0.2-1 px off under blur: the motion blur row's error 0.028 -> 0.027 mm; at 0.25 px the same
# figures, but a second choice and a step more in every sharp decode, against half of them here).
RESELECT_MOVE_PX = 0.5
# Of the pixels where the blurred pattern is flat (changing by less than FLAT_SLOPE of its contrast a pixel: inside a
# cell, they hold nothing of its geometry) the fit keeps one in FLAT_KEEP, for the levels. At 1280 x 960 (cells
# 5.4 px) a tracked frame's fit then takes 1.15 ms from 1.6; the camera bench's figures are the same to 0.0005 mm.
FLAT_KEEP, FLAT_SLOPE = 4, 0.05
# The template is blurred in steps of this many samples, the model taken on from the nearest by the heat equation.
BLUR_STEP_SAMPLES = 0.25
# The blurred patterns kept (each 0.6 MB: a decode's steps make a few, its tracked frames reuse one or two).
BLUR_CACHE = 16
# Fewer pixels than this inside the plate (a tag at the frame's edge) is no fit.
MIN_PIXELS = 64
# The lens's inverse is taken exactly at this many points a side of the box, interpolated between.
LENS_GRID = 6
# Gauss-Newton stops once no corner (nor the blur) moved by more than this (px) in a step, or the steps still to
# come would not, at the rate the last two shrank by (0.001 px gave the camera bench's figures to 0.001 mm; the
# rate saves a step a tracked frame in two: 2.15 steps at 640 x 480), or after MAX_ITERATIONS.
CONVERGED_PX, MAX_ITERATIONS = 0.01, 10
# The range the blur is fitted in (px).
BLUR_RANGE_PX = (0.0, 4.0)
# A fit is given up (the caller keeps its corners) if a corner moved further than this from where it started
# (in cells), or if the pattern's contrast came out below this share of the grey scale.
MAX_MOVE_CELLS, MIN_CONTRAST = 0.5, 0.05
# The marker's corners in tag cells, in the marker's own order (its image's top-left first, clockwise).
MARKER_CORNERS = np.array([[0, 0], [MARKER_CELLS, 0], [MARKER_CELLS, MARKER_CELLS], [0, MARKER_CELLS]], float)


@dataclass(frozen=True)
class Alignment:
    corners: np.ndarray  # (4, 2) pixels, the marker's own order
    blur_px: float  # the fitted point-spread's sigma (px)
    residual: float  # RMS misfit of the pixels, as a share of the pattern's contrast


class TagTemplate:
    """The plate's pattern for one tag id, and its fit to a frame."""

    def __init__(self, tag: TagConfig) -> None:
        plate = cv2.cvtColor(tag_image(tag), cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
        self.pad = tag.border_cells + CANVAS_RIM_CELLS  # cells from the canvas's edge to the marker's square
        side = (MARKER_CELLS + 2 * self.pad) * tag.px_per_cell
        canvas = np.zeros((side, side), np.float32)
        offset = CANVAS_RIM_CELLS * tag.px_per_cell
        canvas[offset : offset + plate.shape[0], offset : offset + plate.shape[1]] = plate
        # The template is the texture itself, a sample per texel (at half as many, 8 a cell, the pattern's own
        # sampling cost the sharp rows half their accuracy: 0.031 mm against 0.015 mm at 640 x 480).
        self.samples = tag.px_per_cell  # template samples per cell
        self.pattern = canvas
        self.pattern.flags.writeable = False
        self.rim = tag.border_cells  # cells from the marker's square to the plate's rim
        # Template samples of tag cells x (the marker's top-left corner at 0): pixel centres at (x + pad) S - 0.5.
        self.corners = self._sample(MARKER_CORNERS)
        self._blurred = lru_cache(maxsize=BLUR_CACHE)(self._blur)  # a run's blurs are a few

    def _sample(self, cells):
        """Template sample coordinates of tag cells (a number or an array)."""
        return (cells + self.pad) * self.samples - 0.5

    def align(self, gray: np.ndarray, corners: np.ndarray, pinhole: PinholeModel, blur_px: float) -> Alignment | None:
        """The marker's corners (4, 2) fitted from `corners` (px, within a fraction of a cell), and the blur from
        `blur_px`; None if the fit runs away."""
        ideal = pinhole.ideal(corners)
        xs, ys = ideal.T.tolist()
        centre = np.array([sum(xs) / len(xs), sum(ys) / len(ys)])
        cell_px = math.sqrt(abs(polygon_area(ideal))) / MARKER_CELLS
        # The homography from the pixels' ideal places (about the tag's centre, in cells) to template samples.
        h = cv2.getPerspectiveTransform(
            ((ideal - centre) / cell_px).astype(np.float32), self.corners.astype(np.float32)
        )
        g = (h / h[2, 2]).ravel()[:8]
        sigma = blur_px
        start = fitted = _mapped_back(g, self.corners)
        contrast = residual = 0.0
        # The pixels are chosen by the blur: the plate's rim (and the floor past it, which the model does not know)
        # reaches RIM_BLUR_SIGMAS of it inward. Where the blur fitted needs a wider margin than the one started
        # with, the pixels are chosen again and the fit goes on from where it is (a narrower one only leaves a
        # little of the quiet zone unread: choosing again there cost a sharp frame's decode 0.25 ms for nothing);
        # so too where the corners moved far from where they were chosen (a decode starts at aruco's).
        box = self.box(gray, corners, pinhole, centre, cell_px)
        margin = chosen_at = None
        per_px = samples_per_px(g, cell_px)  # worked out again with each step's g
        while margin is None or self._choose_again(sigma, per_px, margin, fitted - chosen_at, cell_px):
            margin, chosen_at = self.margin(sigma, per_px), fitted
            chosen = self.pixels(*box, per_px, g, margin, sigma)
            if chosen is None:
                return None
            local, values, sampled = chosen
            work = np.empty((12, values.shape[0]), np.float32)
            last = math.inf
            for _ in range(MAX_ITERATIONS):
                step, sigma_step, contrast, residual = self._step(local, values, g, sigma, per_px, work, sampled)
                sampled = None
                if step is None:
                    return None
                g = g + step
                per_px = samples_per_px(g, cell_px)
                sigma = min(max(sigma + sigma_step, BLUR_RANGE_PX[0]), BLUR_RANGE_PX[1])
                moved = _mapped_back(g, self.corners)
                change = max(max(map(abs, (moved - fitted).ravel().tolist())) * cell_px, abs(sigma_step))
                fitted = moved
                if not math.isfinite(change):
                    return None
                # Converged once this step, or what the steps after it would still move at the rate so far (from a
                # prediction's start the steps shrink 5-15x each), is under CONVERGED_PX.
                rate, last = change / last, change  # 0 after the first step: no rate yet
                if change < CONVERGED_PX or (0 < rate < 1 and change * rate / (1 - rate) < CONVERGED_PX):
                    break
        if contrast < MIN_CONTRAST or np.abs(fitted - start).max() > MAX_MOVE_CELLS:
            return None
        corners = pinhole.distorted(fitted * cell_px + centre)
        return Alignment(corners=corners, blur_px=sigma, residual=residual / contrast)

    @property
    def reach_cells(self) -> float:
        """How far past the marker's square (cells, along its sides) the fit reads the frame, at the most."""
        return self.rim - RIM_MARGIN_CELLS

    def _choose_again(self, sigma: float, per_px: float, margin: float, moved: np.ndarray, cell_px: float) -> bool:
        """Whether a decode's pixels are chosen again: the blur fitted asks a wider margin than they were chosen by,
        or the corners moved (by `moved`, cells) further than RESELECT_MOVE_PX from where they were."""
        return (
            self.margin(sigma, per_px) > margin + MARGIN_SLACK_CELLS or np.abs(moved).max() * cell_px > RESELECT_MOVE_PX
        )

    def margin(self, sigma: float, per_px: float) -> float:
        """How far short of the plate's rim (cells) the fit reads, for a blur of sigma (px) at per_px template samples
        a frame pixel."""
        return max(RIM_MARGIN_CELLS, RIM_BLUR_SIGMAS * sigma * per_px / self.samples)

    def box(
        self,
        gray: np.ndarray,
        corners: np.ndarray,
        pinhole: PinholeModel,
        centre: np.ndarray,
        cell_px: float,
        binning: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The frame's box round the plate: its pixels' ideal places about the tag's centre in cells, homogeneous
        (3, n) float32, and their grey levels (n,), taken once a fit: a second choice of pixels reads the same box.
        Binned, each pixel of the box is a block of binning x binning, its mean at the block's centre: the model
        is the same pattern under a blur wider by the block's spread, on a quarter of the pixels at 2 x 2."""
        reach = (self.rim + 0.5) * cell_px + 2  # out to the plate's rim; half a cell more for the corners' fit
        height, width = gray.shape
        xs, ys = corners.T.tolist()
        x0 = max(math.floor(min(xs) - reach), 0)
        y0 = max(math.floor(min(ys) - reach), 0)
        x1 = min(math.ceil(max(xs) + reach), width - 1)
        y1 = min(math.ceil(max(ys) + reach), height - 1)
        if binning == 1:
            local = _ideal_box(pinhole, np.arange(x0, x1 + 1.0), np.arange(y0, y1 + 1.0), centre, cell_px)
            return local, gray[y0 : y1 + 1, x0 : x1 + 1].ravel()
        b = binning
        nx, ny = max(x1 - x0 + 1, 0) // b, max(y1 - y0 + 1, 0) // b
        if not nx or not ny:  # the plate off the frame: no pixels, no fit
            return np.empty((3, 0), np.float32), np.empty(0, np.float32)
        crop = gray[y0 : y0 + ny * b, x0 : x0 + nx * b].astype(np.float32)
        values = cv2.resize(crop, (nx, ny), interpolation=cv2.INTER_AREA).ravel()  # each block's mean, exactly
        first = (b - 1) / 2  # the first block's centre, from the box's first pixel
        xs, ys = np.arange(nx) * b + (x0 + first), np.arange(ny) * b + (y0 + first)
        return _ideal_box(pinhole, xs, ys, centre, cell_px), values

    def pixels(
        self,
        local: np.ndarray,
        values: np.ndarray,
        per_px: float,
        g: np.ndarray,
        margin: float,
        sigma: float,
        binning: int = 1,
    ):
        """Of the box's pixels (local (3, n), values (n,) grey levels, each of binning x binning frame pixels),
        those the fit reads: those the homography g starts inside the plate's margin, the flat ones thinned: (local,
        values on 0-1 about their mean, the blurred pattern's samples (4, n) there under g), or None if too few. The
        fit moves the pattern by hundredths of a cell, so the set is chosen once (again if the blur asks a wider
        margin or the corners moved far)."""
        uv, w = _mapped(g, local)
        low, high = self._sample(margin - self.rim), self._sample(MARKER_CELLS + self.rim - margin)
        inside = np.flatnonzero(((uv >= low) & (uv <= high)).all(axis=0))
        if len(inside) < MIN_PIXELS:
            return None
        uv = uv.take(inside, axis=1)
        sampled = self.sampled(uv, sigma, per_px)
        # Where the pattern, blurred by sigma, is flat: one pixel in FLAT_KEEP is enough.
        mx, my = sampled[1], sampled[2]
        flat = FLAT_SLOPE / (per_px * binning)  # the pattern's change from one pixel of the box to the next
        keep = mx * mx + my * my > flat * flat
        keep[::FLAT_KEEP] = True
        chosen = inside.compress(keep)
        pixels = values.take(chosen).astype(np.float32) * (1 / 255.0)
        pixels -= float(pixels.sum()) / len(pixels)  # about their mean: the levels' closed form wants no more
        return (
            local.take(chosen, axis=1),
            pixels,
            (uv.compress(keep, axis=1), w.take(chosen), sampled.compress(keep, axis=1)),
        )

    def sampled(self, uv: np.ndarray, sigma: float, per_px: float) -> np.ndarray:
        """The pattern blurred by sigma (px), its gradient and Laplacian, at template samples uv (2, n): (4, n).
        In float32, as the template and remap's maps are: the fit's pixels, places and Jacobian are too (the camera
        bench's figures the same to 0.0001 mm as in float64, the corners within 4e-6 px; a tracked frame's
        instructions 8 % fewer at 640 x 480, 24 % at 1280 x 960, most of them the normal matrix's product)."""
        u, v = uv.astype(np.float32, copy=False)  # two maps: remap reads them faster than one of pairs
        spread = sigma * per_px  # in template samples
        near = _quantised(spread)
        blurred = self._blurred(near)
        found = cv2.remap(blurred, u[None], v[None], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        sampled = np.ascontiguousarray(found.T)  # rows in order: the step reads them whole
        # From the blur made to the one asked for by the heat equation (d/d(sigma^2 / 2) = the Laplacian).
        sampled[0] += (0.5 * (spread * spread - near * near)) * sampled[3]
        return sampled

    def _step(
        self,
        local: np.ndarray,
        values: np.ndarray,
        g: np.ndarray,
        sigma: float,
        per_px: float,
        work: np.ndarray,
        sampled=None,
    ):
        """One Gauss-Newton step: (homography step (8,), blur step, the pattern's contrast, RMS residual). The
        Jacobian's rows and the residual are written into `work` (12, n); `sampled`, the
        pixels' (template places, w, the pattern's samples) under g where they are known already."""
        if sampled is None:
            uv, w = _mapped(g, local)
            samples = self.sampled(uv, sigma, per_px)
        else:
            uv, w, samples = sampled
        m = samples[0]
        # The levels given the geometry (model = black + contrast * pattern), by least squares in closed form. (A
        # gradient of either across the tag, vignetting's, was tried: the vignetting row's error fell from 0.046 to
        # 0.015 mm, but the blurred rows' rose by half and the board-calibration row's past AprilTag 3's.)
        count = len(m)
        contrast = fit_levels(m, values, work[-1])
        # d(model)/d(g): the pattern's gradient (u, v and their mix by the division by w) times the homography's
        # (p, q, 1) terms; the black level's and the contrast's; the blur's (a Gaussian's heat equation: d/d sigma
        # = sigma times its Laplacian, in template samples). Rows 0-8 are the gradient's three terms times (p, q,
        # 1) in one product; row 8 (the w term times 1: h's scale, which moves nothing) is then the black level's.
        terms = np.multiply(samples[1:3], contrast / w)
        radial = terms[0] * uv[0]
        radial += terms[1] * uv[1]
        np.negative(radial, out=radial)
        rows = work[:9].reshape(3, 3, count)
        np.multiply(terms[:, None, :], local[None], out=rows[:2])
        np.multiply(radial, local, out=rows[2])
        work[8] = 1.0
        work[9] = m
        np.multiply(samples[3], contrast * sigma * per_px * per_px, out=work[10])
        # The Jacobian's normal matrix, its product with the residual, r r: work times a copy of itself, transposed
        # (numpy hands work @ work.T to OpenBLAS's ssyrk, 3x slower at these shapes than the general product:
        # 24 against 7.6 us at 11 x 1500, the copy included).
        normal = (work.copy() @ work.T).astype(float)
        solved, step = cv2.solve(normal[:-1, :-1], normal[:-1, -1:], flags=cv2.DECOMP_LU)
        if not solved:
            return None, 0.0, 0.0, 0.0
        step = -step.ravel()
        if not math.isfinite(float(step.sum())):  # a NaN or an infinity anywhere reaches the sum
            return None, 0.0, 0.0, 0.0
        blur_step = float(step[10])
        return step[:8], blur_step, contrast, math.sqrt(float(normal[-1, -1]) / count)

    def _blur(self, sigma: float) -> np.ndarray:
        """The pattern blurred by sigma (template samples), its gradients in x and y and its Laplacian (per sample):
        (h, w, 4)."""
        blurred = (
            self.pattern
            if sigma < 0.05
            else cv2.GaussianBlur(self.pattern, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        )
        grad_x = cv2.Sobel(blurred, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
        grad_y = cv2.Sobel(blurred, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
        laplacian = cv2.Laplacian(blurred, cv2.CV_32F, ksize=1, borderType=cv2.BORDER_REPLICATE)
        return cv2.merge([blurred, grad_x, grad_y, laplacian])


def _ideal_box(pinhole: PinholeModel, xs: np.ndarray, ys: np.ndarray, centre: np.ndarray, cell_px: float) -> np.ndarray:
    """The ideal pinhole positions of the box's pixel centres (at xs (nx,) by ys (ny,), px), row by row, about
    `centre` in cells of cell_px, homogeneous (3, n) in float32. Through a lens, the exact inverse at a
    LENS_GRID-square grid over the box and a bicubic in the pixel's place through them, not the exact inverse at
    every pixel (a third of the fit's time): measured within 0.001 px of it over the camera bench's tags under
    k1 = -0.2 and the paper's lens."""
    nx, ny = len(xs), len(ys)
    out = np.empty((3, ny, nx), np.float32)  # worked out in floats of 64 bits, stored in 32
    out[2] = 1.0
    if not pinhole.has_lens:
        cx, cy = centre.tolist()
        out[0] = ((xs - cx) / cell_px)[None]
        out[1] = ((ys - cy) / cell_px)[:, None]
        return out.reshape(3, -1)
    x0, x1, y0, y1 = float(xs[0]), float(xs[-1]), float(ys[0]), float(ys[-1])
    (cx, hx), (cy, hy) = ((x0 + x1) / 2, max(x1 - x0, 1) / 2), ((y0 + y1) / 2, max(y1 - y0, 1) / 2)
    ideal = (pinhole.ideal(np.column_stack([cx + hx * LENS_GRID_U, cy + hy * LENS_GRID_V])) - centre) / cell_px
    coefficients = LENS_FIT @ ideal  # (16, 2): v^i u^j
    pu, pv = _powers((xs - cx) / hx), _powers((ys - cy) / hy)
    for k in (0, 1):
        out[k] = pv.T @ coefficients[:, k].reshape(4, 4) @ pu
    return out.reshape(3, -1)


def _powers(t: np.ndarray) -> np.ndarray:
    """1, t, t^2, t^3 of each value (n,): (4, n)."""
    return np.stack([np.ones_like(t), t, t * t, t * t * t])


# The lens grid's points in the box's own coordinates (-1 to 1 each way, rows along v), and the least-squares
# bicubic through them (its pseudo-inverse: the same for every box).
_GRID = np.linspace(-1.0, 1.0, LENS_GRID)
LENS_GRID_U, LENS_GRID_V = (axis.ravel() for axis in np.meshgrid(_GRID, _GRID))
LENS_FIT = np.linalg.pinv(np.einsum("iv,ju->vuij", _powers(_GRID), _powers(_GRID)).reshape(LENS_GRID**2, 16))


def fit_levels(m: np.ndarray, values: np.ndarray, residual: np.ndarray) -> float:
    """The pattern's contrast by least squares in closed form, the model being black + contrast * m for the pattern's
    samples m (n,) and the pixels' values (n, about their mean: the black level needs no more); the model's misfit
    (model - values) is written into residual (n,)."""
    centred = m - float(m.sum()) / len(m)
    spread = float(centred @ centred)
    contrast = float(centred @ values) / spread if spread > 0 else 0.0
    np.multiply(centred, contrast, out=residual)
    residual -= values
    return contrast


def _mapped(g: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Homogeneous points local (3, n) through the homography g (8,: h with h[2, 2] = 1): (their places (2, n), their
    w (n,))."""
    h = np.empty(9, local.dtype)
    h[:8] = g
    h[8] = 1.0
    mapped = h.reshape(3, 3) @ local
    w = mapped[2]
    return mapped[:2] / w, w


def samples_per_px(g: np.ndarray, cell_px: float) -> float:
    """Template samples per frame pixel under the homography g (from local places in cells of cell_px px), at the
    tag's centre: the blur's scale is the fitted pattern's, not the corners' the fit started from (aruco's, a few per
    cent small under defocus, took the fitted blur 0.09 px short)."""
    a, b, c, d, e, f, p, q = g.tolist()
    return math.sqrt(abs((a - c * p) * (e - f * q) - (b - c * q) * (d - f * p))) / cell_px


def _quantised(sigma: float) -> float:
    """The template's blur (samples) rounded to a step of BLUR_STEP_SAMPLES (the model is taken on from there by
    the heat equation), so a run's few blurs are made once each."""
    return round(sigma / BLUR_STEP_SAMPLES) * BLUR_STEP_SAMPLES


def _mapped_back(g: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (4, 2) taken back through the homography g (8,: h with h[2, 2] = 1) to its source, by h's adjugate
    (in floats: a 3 x 3 inverse and four points cost numpy more than the arithmetic)."""
    a, b, c, d, e, f, p, q = g.tolist()
    inverse = (
        e - f * q,
        c * q - b,
        b * f - c * e,
        f * p - d,
        a - c * p,
        c * d - a * f,
        d * q - e * p,
        b * p - a * q,
        a * e - b * d,
    )
    out = []
    for x, y in points.tolist():
        w = inverse[6] * x + inverse[7] * y + inverse[8]
        out.append(
            [(inverse[0] * x + inverse[1] * y + inverse[2]) / w, (inverse[3] * x + inverse[4] * y + inverse[5]) / w]
        )
    return np.array(out)


def polygon_area(points: np.ndarray) -> float:
    """The polygon's signed area (shoelace), for points (n, 2)."""
    xy = points.tolist()
    return 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(xy, xy[1:] + xy[:1]))
