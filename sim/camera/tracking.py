"""A tracked frame's tag fitted as a pose on the plate's plane: the decoded pattern moved rigidly, not warped.

Between decodes the tag's pattern is known, and so is the plane it lies on (the plate, at its height, under the
camera's model): the frame round it follows from the robot's pose alone. Gauss-Newton on that pose (the pattern
moved and turned on its plane: three numbers, where the decode's fit has a homography's eight) and the two grey
levels, at the blur the last decode found, fits the prediction to the plate's pixels (TagTemplate's choice of
them, its blurred pattern). The pose is the fit's answer, not four corners for a pose to be fitted to afterwards;
the corners are the pose projected. A step costs half the decode's (five unknowns against ten, no homography's
division), and a square that the fit bent out of shape cannot come out of it.
"""

import math
from dataclasses import dataclass

import cv2
import numpy as np

from sim.camera.alignment import (
    CONVERGED_PX,
    MAX_MOVE_CELLS,
    MIN_CONTRAST,
    TagTemplate,
    fit_levels,
    polygon_area,
    samples_per_px,
)
from sim.camera.pinhole import PinholeModel
from sim.camera.tag import MARKER_CELLS

# A tracked frame reads the plate this much further (cells) short of its rim than a decode does: its start is off
# by up to a pixel, and the floor past the rim, which the model does not know, must stay out of the pixels however
# far the start is off.
TRACK_MARGIN_CELLS = 0.1
# A block of b x b pixels averaged spreads the frame by a box b wide against a pixel's 1: (b^2 - 1) / 12 px^2 more
# variance, and the Gaussian that stands for it fits best a half wider still (the camera bench's 1280 x 960 frames,
# each tracked from 2 mm and 0.5 deg off by draws of its own, ideal / motion blur / defocus 1 px: 0.018 / 0.024 /
# 0.005 mm at 1 times the variance, 0.011 / 0.022 / 0.005 at 1.5, 0.013 / 0.021 / 0.006 at 2).
BLOCK_SPREAD = 1.5


@dataclass(frozen=True)
class PlaneFit:
    pose: np.ndarray  # (x, y, theta) of the robot's axle centre in the world (m, rad)
    ideal: np.ndarray  # (4, 2) the marker's corners at that pose, ideal pinhole pixels, the marker's own order
    residual: float  # RMS misfit of the pixels, as a share of the pattern's contrast


class PlateView:
    """The plate's plane as one camera model sees it: the marker's corners at a robot pose, in ideal pixels."""

    def __init__(self, pinhole: PinholeModel, plate_height: float, layout: np.ndarray) -> None:
        self.pinhole, self.layout = pinhole, layout
        # The plate's plane (world x, y, 1 at plate_height) to ideal pinhole pixels (homogeneous), and back.
        self.to_ideal = pinhole.plane_to_ideal(plate_height)
        self.to_plane = np.linalg.inv(self.to_ideal)
        self._to_ideal, self._layout = self.to_ideal.ravel().tolist(), layout.tolist()  # for a few points in floats

    def ideal_corners(self, pose: np.ndarray) -> np.ndarray:
        """The marker's corners (4, 2) with the robot at pose (x, y, theta), ideal pinhole pixels (in floats: four
        points cost numpy more than the arithmetic)."""
        x, y, theta = pose.tolist()
        c, s = math.cos(theta), math.sin(theta)
        h0, h1, h2, h3, h4, h5, h6, h7, h8 = self._to_ideal
        corners = []
        for lx, ly in self._layout:
            wx, wy = x + c * lx - s * ly, y + s * lx + c * ly
            w = h6 * wx + h7 * wy + h8
            corners.append([(h0 * wx + h1 * wy + h2) / w, (h3 * wx + h4 * wy + h5) / w])
        return np.array(corners)


class PlaneTracker:
    """The tag's pattern on the plate's plane as one camera model sees it; fit() finds its pose in a frame."""

    def __init__(self, template: TagTemplate, plate: PlateView) -> None:
        self.template, self.plate, self.pinhole = template, plate, plate.pinhole
        layout = plate.layout
        # The robot's frame (m, about the axle: the marker's centre) to template samples about the marker's centre:
        # a similarity, mirrored (the texture's rows run down the image, the robot's y to its left).
        self.centre = template.corners.mean(axis=0)
        self.to_template = np.linalg.lstsq(layout, template.corners - self.centre, rcond=None)[0].T
        self.from_template = np.linalg.inv(self.to_template)
        # A turn of the pattern by phi on the template is a turn of the robot by -phi, or +phi through the mirror.
        self.turn_sign = 1.0 if np.linalg.det(self.to_template) < 0 else -1.0
        # How far a turn moves the marker's corners (samples a radian).
        self.radius = float(np.hypot(*(template.corners[0] - self.centre)))
        self._centre_column = self.centre.astype(np.float32)[:, None]  # for the pixels' places, float32 as theirs

    def fit(
        self,
        gray: np.ndarray,
        pose: np.ndarray,
        corners: np.ndarray,
        ideal: np.ndarray,
        blur_px: float,
        iterations: int,
        binning: int = 1,
    ) -> PlaneFit | None:
        """The robot's pose (x, y, theta) fitted from `pose`, whose marker corners are `corners` (4, 2) in the frame
        (`ideal` their ideal pinhole places), at a blur of blur_px; None if the fit runs away. binning: the frame
        read in blocks (TagTemplate.box)."""
        template = self.template
        xs, ys = ideal.T.tolist()
        centre = (sum(xs) / 4, sum(ys) / 4)
        cell_px = math.sqrt(abs(polygon_area(ideal))) / MARKER_CELLS
        box = template.box(gray, corners, self.pinhole, np.array(centre), cell_px, binning)
        # The box's places (cells about the tag's centre) to template samples at the start's pose: one homography.
        g = self._homography(pose, centre, cell_px)
        per_px = samples_per_px(g, cell_px)  # the same at every step: the pattern only moves and turns
        extra = BLOCK_SPREAD * (binning * binning - 1) / 12  # a block's spread past a pixel's own (px^2)
        sigma = math.sqrt(blur_px * blur_px + extra)
        chosen = template.pixels(*box, per_px, g, template.margin(sigma, per_px) + TRACK_MARGIN_CELLS, sigma, binning)
        if chosen is None:
            return None
        _, values, (start, _, samples) = chosen
        # Each pixel's template place at the start, about the marker's centre; the fit turns them by phi and moves
        # them by (tu, tv) samples.
        start = start - self._centre_column
        work = np.empty((6, values.shape[0]), np.float32)
        phi = tu = tv = contrast = residual = 0.0
        last = math.inf
        for _ in range(iterations):
            if samples is None:
                c, s = math.cos(phi), math.sin(phi)
                here = np.array([[c, -s], [s, c]], np.float32) @ start
                here[0] += tu
                here[1] += tv
                samples = template.sampled(here + self._centre_column, sigma, per_px)
            else:
                here = start
            solved = _step(here, values, samples, work)
            if solved is None:
                return None
            (du, dv, dphi), contrast, residual = solved
            samples = None
            # The step's turn about the marker's centre, then its move, after what the fit had.
            c, s = math.cos(dphi), math.sin(dphi)
            tu, tv, phi = c * tu - s * tv + du, s * tu + c * tv + dv, phi + dphi
            change = (math.hypot(du, dv) + abs(dphi) * self.radius) / per_px  # the most a corner moved (px)
            # Converged as TagTemplate.align is: this step, or the steps still to come at the rate so far.
            rate, last = change / last, change
            if change < CONVERGED_PX or (0 < rate < 1 and change * rate / (1 - rate) < CONVERGED_PX):
                break
        moved_cells = (math.hypot(tu, tv) + abs(phi) * self.radius) / template.samples
        if contrast < MIN_CONTRAST or moved_cells > MAX_MOVE_CELLS:
            return None
        fitted = self._pose(pose, phi, tu, tv)
        return PlaneFit(pose=fitted, ideal=self.plate.ideal_corners(fitted), residual=residual / contrast)

    def _homography(self, pose: np.ndarray, centre: tuple[float, float], cell_px: float) -> np.ndarray:
        """g (8,: h with h[2, 2] = 1) from the box's places (cells of cell_px about `centre`, ideal pixels) to
        template samples with the robot at `pose`: to the plane, to the robot's frame, to the template."""
        x, y, theta = pose.tolist()
        c, s = math.cos(theta), math.sin(theta)
        (a00, a01), (a10, a11) = self.to_template.tolist()
        # The world to template samples: the template's similarity after the robot's frame (R(theta)^T (w - t)).
        m00, m01, m10, m11 = a00 * c - a01 * s, a00 * s + a01 * c, a10 * c - a11 * s, a10 * s + a11 * c
        u0, v0 = self.centre.tolist()
        world_to_template = np.array(
            [[m00, m01, u0 - m00 * x - m01 * y], [m10, m11, v0 - m10 * x - m11 * y], [0.0, 0.0, 1.0]]
        )
        local_to_plane = self.plate.to_plane * [cell_px, cell_px, 1.0]  # the box's cells about `centre` to the plane
        local_to_plane[:, 2] = self.plate.to_plane @ [centre[0], centre[1], 1.0]
        h = world_to_template @ local_to_plane
        return (h / h[2, 2]).ravel()[:8]

    def _pose(self, pose: np.ndarray, phi: float, tu: float, tv: float) -> np.ndarray:
        """The pose whose pattern is the start's turned by phi about the marker's centre and moved by (tu, tv)
        samples: a turn of turn_sign * phi, and the move taken back to the world through the turned robot."""
        x, y, theta = pose.tolist()
        theta += self.turn_sign * phi
        (du, dv) = (self.from_template @ np.array([tu, tv])).tolist()  # in the fitted robot's own frame (m)
        c, s = math.cos(theta), math.sin(theta)
        return np.array([x - (c * du - s * dv), y - (s * du + c * dv), theta])


def _step(here: np.ndarray, values: np.ndarray, samples: np.ndarray, work: np.ndarray):
    """One Gauss-Newton step on the pattern's move (tu, tv) and turn (phi), with the levels in closed form:
    ((du, dv, dphi), the pattern's contrast, RMS residual), or None. here (2, n): the pixels' template places about
    the marker's centre; samples (4, n): the blurred pattern there (TagTemplate.sampled); work (6, n): scratch."""
    m = samples[0]
    count = len(m)
    contrast = fit_levels(m, values, work[5])
    # d(model)/d(tu, tv): the pattern's gradient; d/d(phi): the gradient across the radius (u, v) -> (-v, u).
    np.multiply(samples[1], contrast, out=work[0])
    np.multiply(samples[2], contrast, out=work[1])
    np.multiply(work[1], here[0], out=work[2])
    work[2] -= work[0] * here[1]
    work[3] = 1.0
    work[4] = m
    normal = (work.copy() @ work.T).astype(float)  # the general product, as TagTemplate's step (not ssyrk)
    solved, step = cv2.solve(normal[:5, :5], normal[:5, 5:], flags=cv2.DECOMP_LU)
    if not solved:
        return None
    du, dv, dphi = (-step[:3, 0]).tolist()
    if not math.isfinite(du + dv + dphi):
        return None
    return (du, dv, dphi), contrast, math.sqrt(float(normal[5, 5]) / count)
