"""Decoding the robot's tag in an overhead frame: cv2.aruco on a region of interest, then the planar pose.

At 640 x 480 over a 4 x 3 m arena the tag's cells are about 2.7 px wide, too few for the decoder,
so the region around the tag is upsampled before decoding. aruco's corners are refined by the whole decoded
pattern fitted to the frame under a fitted blur (sim/camera/alignment.py), which neighbouring cells cannot pull
as they pull an edge; where that fit gives up from aruco's corners, lines fitted to the marker's four sub-pixel
edges give it a second start (and, with detector.pattern_fit = false, the corners). The robot pose comes from the
four corners: each pixel's ray meets the plate's plane at its known height, and a rigid 2-D fit of the
tag's corner layout to those points gives (x, y, theta) of the axle centre.
"""

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from planner.bounds import bounded, check_bounds
from sim.camera.alignment import TagTemplate
from sim.camera.edge_fit import EDGE_CROP_PX, EdgeFit
from sim.camera.pinhole import PinholeModel
from sim.camera.plate_search import PlateSearch
from sim.camera.tag import TagConfig, dictionary
from sim.camera.tracking import PlaneTracker, PlateView


@dataclass(frozen=True, kw_only=True)
class DetectorConfig:
    """upscale: ROI magnification before decoding; roi_scale: ROI side in plate widths around the prediction. The
    pose is fitted on the plate's plane (each corner's ray meets it, then a rigid 2-D fit)."""

    upscale: int = bounded(4, 1, 8, "ROI magnification; 8 already makes a 1000 px ROI")
    roi_scale: float = bounded(2.5, 1.2, 10.0, "ROI side in plate widths")
    # Plate blobs in the full frame are found by brightness, relative to the frame's white (the level of its
    # brightest pixels, a tenth of a plate's white): over plate_level of it first (0: skip that), then over
    # the mean around them (a window of two plate widths) by plate_contrast of it, which follows vignetting
    # and blur.
    plate_level: float = bounded(0.92, 0.0, 1.0, "share of the frame's white; 0 for the local search alone")
    plate_contrast: float = bounded(0.08, 0.005, 0.8, "share of the frame's white over the local mean")
    # Edge refinement: samples per side (0 turns it off) and how far across the edge to look (px).
    edge_samples: int = bounded(24, 0, 64, "per side; 0 turns the edge fit off")
    edge_reach_px: float = bounded(2.0, 0.5, 5.0, "px across each edge")
    # The corners from the whole decoded pattern, blurred by a fitted point-spread and aligned to the frame
    # (sim/camera/alignment.py), started from aruco's (from the edge fit's where that gives up), and on a tracked
    # frame fitted as the robot's pose on the plate's plane (sim/camera/tracking.py); false: the edge fit's corners
    # as they are (a tracked frame 10-35 % slower than the pattern's, at several times the error under blur or
    # defocus: BENCHMARKS.md "Camera").
    pattern_fit: bool = True
    # Tracking between decodes: with a full predicted pose, the pattern (without pattern_fit, the edges) is fitted
    # around the predicted corners without decoding; every `verify_every` frames the marker is decoded again (1:
    # always).
    verify_every: int = bounded(10, 1, 1000, "frames between decodes while tracking")
    # A tracked fit is kept only if the corners moved less than this from the prediction (px) and the
    # square's layout fits the plane points this well (m); otherwise the frame is decoded.
    track_max_shift_px: float = bounded(1.0, 0.05, 20.0, "px")
    track_max_residual_m: float = bounded(0.0005, 1e-6, 0.05, "m")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True)
class Detection:
    corners: np.ndarray  # (4, 2) pixel corners in the marker's own order
    pose: np.ndarray  # (x, y, theta) of the axle centre in the world (m, rad)
    residual_m: float  # RMS misfit of the corner layout on the plate's plane (m)
    full_frame: bool  # found by the full-frame search rather than around the prediction
    tracked: bool = False  # its edges were tracked from the prediction, without decoding the marker


def tag_layout(tag: TagConfig) -> np.ndarray:
    """The marker's corners (4, 2) in the robot's frame (m): x forward, y left; centred on the axle.

    The marker's top edge (corners 0 -> 1) runs along the robot's heading, on its left side.
    """
    h = tag.size_m / 2
    return np.array([[-h, h], [h, h], [h, -h], [-h, -h]])


def rigid_fit(body: np.ndarray, world: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares (x, y, theta) with world = R(theta) body + (x, y), for points (n, 2); also the RMS residual.
    In floats: for the tag's four corners, a frame's worth of numpy calls costs more than the sums."""
    n = len(body)
    bx, by = body.T.tolist()
    wx, wy = world.T.tolist()
    bcx, bcy, wcx, wcy = sum(bx) / n, sum(by) / n, sum(wx) / n, sum(wy) / n
    bx, by = [v - bcx for v in bx], [v - bcy for v in by]
    wx, wy = [v - wcx for v in wx], [v - wcy for v in wy]
    cross = sum(p * q for p, q in zip(bx, wy)) - sum(p * q for p, q in zip(by, wx))
    dot = sum(p * q for p, q in zip(bx, wx)) + sum(p * q for p, q in zip(by, wy))
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    # The fit's points minus the world's, both about their centroids.
    misfit = sum((c * x - s * y - u) ** 2 + (s * x + c * y - v) ** 2 for x, y, u, v in zip(bx, by, wx, wy))
    return np.array([wcx - (c * bcx - s * bcy), wcy - (s * bcx + c * bcy), theta]), theta, math.sqrt(misfit / n)


class TagDetector:
    """Finds the robot's tag (one id) in grey frames and returns its pose, or None for a missed frame."""

    def __init__(self, pinhole: PinholeModel, tag: TagConfig, plate_height: float, config: DetectorConfig) -> None:
        self.pinhole = pinhole
        self.tag = tag
        self.plate_height = plate_height
        self.config = config
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = max(3, config.upscale)
        params.cornerRefinementMaxIterations = 50
        params.cornerRefinementMinAccuracy = 0.01
        # Adaptive thresholds over windows of one cell of the upscaled ROI to two (OpenCV's default also tries
        # 3 px, which on cells ~11 px wide only binarises noise, at 40 % of detectMarkers' time).
        cell_px = config.upscale * pinhole.pixels_per_m(plate_height) * tag.cell_m
        smallest = max(3, 2 * math.ceil((cell_px - 1) / 2) + 1)  # odd sizes only
        largest = max(smallest, 2 * math.ceil((2 * cell_px - 1) / 2) + 1)
        params.adaptiveThreshWinSizeMin, params.adaptiveThreshWinSizeMax = smallest, largest
        params.adaptiveThreshWinSizeStep = max(largest - smallest, 1)
        self.detector = cv2.aruco.ArucoDetector(dictionary(), params)
        # Second passes, tried only when the first finds no marker of this id: the adaptive threshold's constant
        # either side of OpenCV's 7, then the marker's bits read with the most error correction 36h11 allows (and
        # its border half wrong). Through the paper's chain the first pass loses 2 frames of 150 (a cell's edge
        # binarised into its neighbour), each decoded at either constant; at 1280 x 960 under 50-70 ms of motion
        # blur it reads 0-58 % (the smeared cells' bits come out wrong) and the tolerant pass every frame.
        self.fallbacks = [
            cv2.aruco.ArucoDetector(dictionary(), _second_pass(params, adaptiveThreshConstant=constant))
            for constant in FALLBACK_THRESHOLD_CONSTANTS
        ]
        tolerant = _second_pass(params, maxErroneousBitsInBorderRate=0.6, errorCorrectionRate=1.0)
        self.fallbacks.append(cv2.aruco.ArucoDetector(dictionary(), tolerant))
        self.layout = tag_layout(tag)
        self.template = TagTemplate(tag) if config.pattern_fit else None
        # The plate's plane in this camera (a pose's expected corners), and a tracked frame's pattern fitted as the
        # robot's pose on it (sim/camera/tracking.py).
        self.plate = PlateView(pinhole, plate_height, self.layout)
        self.tracker = PlaneTracker(self.template, self.plate) if self.template else None
        self.blur_px = INITIAL_BLUR_PX  # the point-spread's sigma the last decode's pattern fit found (px)
        self.decoded_misfit = 0.0  # and its misfit (RMS, a share of the pattern's contrast)
        # The plate's side in pixels at the plate's height, from the camera model.
        self.plate_px = pinhole.pixels_per_m(plate_height) * tag.plate_side_m
        # A tracked frame's pattern fit reads blocks of this many pixels a side (TRACK_BINNED_CELL_PX).
        self.track_binning = max(1, int(self.plate_px / tag.plate_cells / TRACK_BINNED_CELL_PX))
        # The full-frame search for the plate's blobs (sim/camera/plate_search.py).
        self.search = PlateSearch(config, tag, self.plate_px)
        self.search_scale = self.search.scale  # the factor it shrinks the frame by (1: it does not)
        self.decoded_residual_m = 0.0  # the layout's misfit at the last decode
        self.since_decode = 0  # frames since the marker was last decoded; 0 when it was lost
        # (predicted pose, (its corners, their ideal places)), the last asked for
        self._expected: tuple[tuple, tuple[np.ndarray, np.ndarray]] | None = None
        self.edges = EdgeFit(pinhole, config.edge_samples, config.edge_reach_px)

    def detect(
        self,
        gray: np.ndarray,
        predicted: np.ndarray | None,
        search: bool = True,
        track: bool = True,
        decode: bool = True,
    ) -> Detection | None:
        """The tag's pose in this frame, or None. predicted: (x, y) or (x, y, theta) of the robot, if known.

        With a full predicted pose and a recent decode, the tag is tracked (its pattern fitted as a pose, or its
        edges); else the marker is decoded around the predicted position, and failing that (when `search`) in the
        whole frame. track / decode false leave that stage out (a caller that reads the tag's surroundings only to
        track it, then more of the frame to decode it).
        """
        if track and self.tracks(predicted):
            tracked = self._track(gray, np.asarray(predicted, dtype=float))
            if tracked is not None:
                self.since_decode += 1
                return tracked
        if not decode:
            return None
        found = self._decode(gray, predicted, search)
        self.since_decode = 0 if found is None else 1
        if found is not None:
            self.decoded_residual_m = found.residual_m
        return found

    def _decode(self, gray: np.ndarray, predicted: np.ndarray | None, search: bool) -> Detection | None:
        if predicted is not None:
            centre = self.pinhole.project(np.array([[predicted[0], predicted[1], self.plate_height]]))[0]
            found = self._decode_around(gray, centre)
            if found is not None:
                return self.fit(found, full_frame=False)
        if not search:
            return None
        for centre in self.search.candidates(gray):
            found = self._decode_around(gray, centre)
            if found is not None:
                return self.fit(found, full_frame=True)
        return None

    def tracks(self, predicted: np.ndarray | None) -> bool:
        """Whether a frame with this prediction is tracked first (a full pose, and a decode not long ago)."""
        return predicted is not None and len(predicted) == 3 and 0 < self.since_decode < self.config.verify_every

    def expected_corners(self, predicted: np.ndarray) -> np.ndarray:
        """The pixels (4, 2) that the tag's corners project to with the robot at the predicted pose (x, y, theta);
        the last pose's kept (a capture asks for its window, then the track for its corners)."""
        return self._expected_both(predicted)[0]

    def _expected_both(self, predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """expected_corners(), and their ideal pinhole places (4, 2)."""
        key = tuple(predicted.tolist())
        if self._expected is None or self._expected[0] != key:
            ideal = self.plate.ideal_corners(predicted)
            self._expected = key, (self.pinhole.distorted(ideal), ideal)
        return self._expected[1]

    def track_reach_px(self) -> float:
        """How far (px) past the expected corners tracking reads the frame: the pattern fit's plate (the white
        round the marker, short of its rim, at any heading; and as far again as the fit may move), or the edge
        fit's crop."""
        if self.template is not None:
            cell_px = self.plate_px / self.tag.plate_cells
            return math.sqrt(2) * self.template.reach_cells * cell_px + self.config.track_max_shift_px + 1
        return self.config.edge_reach_px + EDGE_CROP_PX

    def _track(self, gray: np.ndarray, predicted: np.ndarray) -> Detection | None:
        """The tag fitted round the corners the predicted pose projects to, without decoding: the whole pattern as
        the robot's pose on the plate's plane (with pattern_fit; its misfit within TRACK_MISFIT_FACTOR of the last
        decode's), else the edges (each side's profile clean, the square's layout fitting them); None unless the
        fit is clean and stays within track_max_shift_px of the prediction."""
        expected, expected_ideal = self._expected_both(predicted)
        if self.tracker is not None:
            fitted = self.tracker.fit(
                gray, predicted, expected, expected_ideal, self.blur_px, TRACK_ITERATIONS, self.track_binning
            )
            if fitted is None or fitted.residual > TRACK_MISFIT_FACTOR * self.decoded_misfit + TRACK_MISFIT_SLACK:
                return None
            corners = self.pinhole.distorted(fitted.ideal)
            if max(map(abs, (corners - expected).ravel().tolist())) > self.config.track_max_shift_px:
                return None
            # The layout fits the fitted pose's corners exactly: the fit moved the square, it never bent it.
            return Detection(corners=corners, pose=fitted.pose, residual_m=0.0, full_frame=False, tracked=True)
        corners = self.refine_edges(gray, expected, strict=True)
        if corners is None or max(map(abs, (corners - expected).ravel().tolist())) > self.config.track_max_shift_px:
            return None
        found = self.fit(corners, full_frame=False)
        # A blurred tag's fitted square is as far from its layout when decoded: the gate scales with that misfit.
        gate = max(self.config.track_max_residual_m, TRACK_RESIDUAL_FACTOR * self.decoded_residual_m)
        return dataclasses.replace(found, tracked=True) if found.residual_m <= gate else None

    def _decode_around(self, gray: np.ndarray, centre: np.ndarray) -> np.ndarray | None:
        half = int(math.ceil(self.config.roi_scale * self.plate_px / 2))
        x0, y0 = int(round(centre[0])) - half, int(round(centre[1])) - half
        h, w = gray.shape
        xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + 2 * half, w), min(y0 + 2 * half, h)
        if xb - xa < 8 or yb - ya < 8:
            return None
        s = self.config.upscale
        roi = cv2.resize(gray[ya:yb, xa:xb], None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC)
        # The decoder, then its second passes (other binarisations of the same ROI) before the frame is lost.
        for detector in (self.detector, *self.fallbacks):
            corners, ids, _ = detector.detectMarkers(roi)
            for marker, marker_id in zip(corners, () if ids is None else ids.reshape(-1)):
                if marker_id == self.tag.id:
                    # Pixel centres map as (u + 0.5) / s - 0.5 under cv2.resize's half-pixel alignment.
                    found = (marker.reshape(4, 2) + 0.5) / s - 0.5 + np.array([xa, ya])
                    return self._refined(gray, found)
        return None

    def _refined(self, gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
        """A decode's corners (4, 2) refined from aruco's: by the whole pattern's fit (started from them, and from
        the edge fit's if it gives up there), else by the edge fit alone."""
        if self.template is not None and (fitted := self._pattern_fitted(gray, corners)) is not None:
            return fitted
        if not self.config.edge_samples:
            return corners
        edges = self.refine_edges(gray, corners)
        if self.template is not None and (fitted := self._pattern_fitted(gray, edges)) is not None:
            return fitted
        return edges

    def _pattern_fitted(self, gray: np.ndarray, corners: np.ndarray) -> np.ndarray | None:
        """A decode's corners (4, 2) from the whole pattern's fit, started from `corners` and INITIAL_BLUR_PX (one
        frame's fit depends on no other's), its blur kept for the frames tracked after it; None if the fit gives
        up."""
        aligned = self.template.align(gray, corners, self.pinhole, INITIAL_BLUR_PX)
        if aligned is None:
            return None
        self.blur_px, self.decoded_misfit = aligned.blur_px, aligned.residual
        return aligned.corners

    def refine_edges(self, gray: np.ndarray, corners: np.ndarray, strict: bool = False) -> np.ndarray | None:
        """Corners re-estimated from the marker's four sub-pixel edges (sim/camera/edge_fit.py); None where strict
        and the edges do not run from the marker's black to the quiet zone's white."""
        return self.edges.refine(gray, corners, strict)

    def fit(self, corners: np.ndarray, full_frame: bool = True) -> Detection:
        """The robot's pose from the marker's four corners (4, 2), pixels in the marker's own order."""
        world = self.pinhole.intersect_plane(corners, self.plate_height)[:, :2]
        pose, _, residual = rigid_fit(self.layout, world)
        return Detection(corners=corners, pose=pose, residual_m=residual, full_frame=full_frame)


# A tracked fit may miss the layout by this many times the last decode's misfit (or track_max_residual_m).
TRACK_RESIDUAL_FACTOR = 3.0
# The adaptive threshold's constants of the decoder's second passes (OpenCV's first is 7).
FALLBACK_THRESHOLD_CONSTANTS = (10.0, 4.0)
# The pattern fit's first guess at the point-spread's sigma (px): a defocus of about a pixel converges in 3-5 steps.
INITIAL_BLUR_PX = 0.8
# The most Gauss-Newton steps of a tracked frame's pattern fit, from the predicted pose at the last decode's blur
# (it stops once converged: two or three in the loop). Started from the edge fit's corners instead it took two, but
# the edge fit cost more than the step it saved (paper_ideal: 1.55 against 1.24 ms of detection a frame).
TRACK_ITERATIONS = 4
# A tracked frame's pattern fit reads the frame in blocks of b x b pixels, their means, b the most that leaves a cell
# this many blocks wide: 1 at 640 x 480 (cells 2.7 px), 2 at 1280 x 960. A decode reads every pixel; a tracked frame
# needs a hundredth of a pixel, and a quarter of the pixels carry it (the camera bench's 1280 x 960 frames, each
# tracked from 2 mm and 0.5 deg off: 0.011 / 0.022 / 0.005 mm ideal / motion blur / defocus 1 px against 0.012 /
# 0.042 / 0.005 mm on every pixel, in two-thirds of the time; AprilTag 3's 0.060 / 0.054 / 0.047 mm).
TRACK_BINNED_CELL_PX = 2.5
# A tracked frame's pattern fit is kept if its misfit is within this many times the last decode's, plus this share
# of the contrast (the paper's chain: decodes 0.029, tracked frames 0.022 at the median, 0.032 at most).
TRACK_MISFIT_FACTOR, TRACK_MISFIT_SLACK = 2.0, 0.02


def _second_pass(params: cv2.aruco.DetectorParameters, **changes) -> cv2.aruco.DetectorParameters:
    """The first pass's corner refinement and threshold windows, with `changes` over OpenCV's other defaults."""
    second = cv2.aruco.DetectorParameters()
    for name in (
        "cornerRefinementMethod",
        "cornerRefinementWinSize",
        "cornerRefinementMaxIterations",
        "cornerRefinementMinAccuracy",
        "adaptiveThreshWinSizeMin",
        "adaptiveThreshWinSizeMax",
        "adaptiveThreshWinSizeStep",
    ):
        setattr(second, name, getattr(params, name))
    for name, value in changes.items():
        setattr(second, name, value)
    return second
