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
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from planner.bounds import bounded, check_bounds
from sim.camera.alignment import TagTemplate
from sim.camera.pinhole import PinholeModel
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
        # The frame's white is the level its brightest pixels reach: a tenth of the plate's white area.
        self.white_pixels = max(4, int(0.1 * self.plate_px**2 * (1 - (tag.size_m / tag.plate_side_m) ** 2)))
        # The factor the full-frame search shrinks the frame by to find the plate's blobs (1: it does not).
        self.search_scale = max(1, int(self.plate_px // SEARCH_PLATE_PX))
        self.decoded_residual_m = 0.0  # the layout's misfit at the last decode
        self.since_decode = 0  # frames since the marker was last decoded; 0 when it was lost
        # (predicted pose, (its corners, their ideal places)), the last asked for
        self._expected: tuple[tuple, tuple[np.ndarray, np.ndarray]] | None = None
        # The edge fit's sampling, fixed by the config: along each side but its last SIDE_MARGIN at either end,
        # where the corners round the edge off, and across it in quarter pixels.
        self._along = np.linspace(SIDE_MARGIN, 1 - SIDE_MARGIN, config.edge_samples)
        self._across = np.arange(-config.edge_reach_px, config.edge_reach_px + 1e-9, 0.25)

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
        for centre in self._plate_candidates(gray):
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

    def _plate_candidates(self, gray: np.ndarray) -> Iterator[np.ndarray]:
        """Centres of bright blobs about the plate's size: those over plate_level of the frame's white first (an
        evenly lit white plate), then those brighter than their surroundings (a dim, vignetted or blurred one);
        largest first. Lazily: the second kind's mask (an adaptive threshold, the search's dearest filter) is made
        only if no blob of the first kind decodes.

        Where the plate spans more than 2 * SEARCH_PLATE_PX, the blobs are looked for in the frame shrunk by a whole
        factor (a plate still SEARCH_PLATE_PX across, or more), and each is then measured at full resolution in a
        window of its own, as the whole frame would have found it: the same centres at a quarter of the cost or
        less (connectedComponentsWithStats and the adaptive threshold were three quarters of a search). The first
        kind's blobs are measured first in the windows of the shrunk frame's first kind, then (if none decodes) in
        those of its second too (shrinking dims a plate's thin ring of white below plate_level), and last round the
        shrunk frame's specks of the first kind."""
        white = _frame_white(gray, self.white_pixels)
        if self.search_scale == 1:
            for kind in (0, 1):
                blobs = self._blobs(gray, white, (0, 0), self.plate_px, PLATE_BOUNDS, (kind,))
                yield from (centre for _, centre, _, _ in blobs)
            return
        k = self.search_scale
        height, width = gray.shape
        small = cv2.resize(
            gray[: height - height % k, : width - width % k], None, fx=1 / k, fy=1 / k, interpolation=cv2.INTER_AREA
        )
        found: dict[int, list[tuple[float, tuple[float, float]]]] = {0: [], 1: []}
        measured: list[np.ndarray] = []  # where windows were measured: a blob of both masks is measured once

        def measure(near: np.ndarray, kinds: tuple[int, ...]) -> None:
            for kind, area, centre in self._blobs_near(gray, white, near, kinds):
                if all(np.abs(np.subtract(centre, other)).max() > 0.5 for _, other in found[kind]):
                    found[kind].append((area, centre))

        def rough(blobs: list, bounds: tuple) -> Iterator[np.ndarray]:
            (side_lo, side_hi), (area_lo, area_hi) = bounds
            for _, centre, area, side in blobs:
                if not (side_lo <= side <= side_hi and area_lo <= area / (self.plate_px / k) ** 2 <= area_hi):
                    continue
                near = centre * k + (k - 1) / 2
                if all(np.abs(near - other).max() > k for other in measured):
                    measured.append(near)
                    yield near

        # The shrunk frame's first kind down to its specks (the search's last try), its rough blobs first.
        specks = self._blobs(small, white, (0, 0), self.plate_px / k, SPECK_BOUNDS, (0,))
        for near in list(rough(specks, ROUGH_BOUNDS)):
            measure(near, (0,))
        given = len(found[0])  # found[0] keeps the order the blobs were found in
        yield from (np.array(centre) for _, centre in sorted(found[0], key=lambda c: -c[0]))
        for near in list(measured):
            measure(near, (1,))
        brighter = self._blobs(small, white, (0, 0), self.plate_px / k, ROUGH_BOUNDS, (1,))
        for near in list(rough(brighter, ROUGH_BOUNDS)):
            measure(near, (0, 1))
        yield from (np.array(centre) for _, centre in sorted(found[0][given:], key=lambda c: -c[0]))
        yield from (np.array(centre) for _, centre in sorted(found[1], key=lambda c: -c[0]))
        # Last, round the shrunk frame's specks of the first kind: shrunk, a plate's thin ring can break into pieces
        # smaller than a rough blob, and its second kind run into the dark past a lens's corner (the paper's chain
        # at 1280 x 960 lost a frame of 150 so, its plate vignetted and foreshortened at the image's edge).
        # Only a blob with the marker's black inside it is worth a decode here (the floor's noise under a dim
        # frame's white makes blobs of this kind too).
        tried = len(found[0]), len(found[1])
        for near in list(rough(specks, SPECK_BOUNDS)):
            if self._dark_inside(gray, near, white, self.plate_px):  # a speck lies within a plate of the marker
                measure(near, (0, 1))
        for kind in (0, 1):
            for _, centre in sorted(found[kind][tried[kind] :], key=lambda c: -c[0]):
                if self._dark_inside(gray, centre, white, self.plate_px / 3):
                    yield np.array(centre)

    def _masks(
        self, gray: np.ndarray, white: float, plate_px: float, kinds: tuple[int, ...]
    ) -> list[tuple[int, np.ndarray]]:
        """The two ways a plate stands out, as (kind, mask), those of `kinds`: 0, over plate_level of the frame's
        white (closed up: a blurred ring of white breaks into pieces at this level); 1, over its surroundings' mean
        by plate_contrast of the white, smoothed first so that read noise does not break the plate into specks."""
        masks = []
        full = plate_px == self.plate_px
        if 0 in kinds and self.config.plate_level:
            bright = cv2.threshold(gray, self.config.plate_level * white, 255, cv2.THRESH_BINARY)[1]
            masks.append((0, cv2.dilate(bright, np.ones((3, 3), np.uint8), iterations=2 if full else 1)))
        if 1 in kinds:
            block = 2 * int(plate_px) + 1
            smooth = cv2.GaussianBlur(gray, (0, 0), 1.0) if full else gray  # a shrunk frame is averaged already
            masks.append(
                (
                    1,
                    cv2.adaptiveThreshold(
                        smooth,
                        255,
                        cv2.ADAPTIVE_THRESH_MEAN_C,
                        cv2.THRESH_BINARY,
                        block,
                        -self.config.plate_contrast * white,
                    ),
                )
            )
        return masks

    def _blobs(
        self,
        gray: np.ndarray,
        white: float,
        offset: tuple[int, int],
        plate_px: float,
        bounds: tuple,
        kinds: tuple[int, ...],
    ) -> list[tuple[int, np.ndarray, float, float]]:
        """Every blob of the masks of `kinds` about the plate's size (bounds: side and area, in plates), as (kind,
        centre in the frame, area in pixels, side in plates): each kind's largest first."""
        out = []
        (side_lo, side_hi), (area_lo, area_hi) = bounds
        for kind, mask in self._masks(gray, white, plate_px, kinds):
            count, stats, centroids = _components(mask)
            # The plate's white is a ring round the marker: judged by its extent, which a lens's corner shrinks.
            side = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]) / plate_px
            area = stats[:, cv2.CC_STAT_AREA] / plate_px**2
            keep = [i for i in range(1, count) if side_lo <= side[i] <= side_hi and area_lo <= area[i] <= area_hi]
            keep.sort(key=lambda i: -stats[i, cv2.CC_STAT_AREA])
            out += [(kind, centroids[i] + offset, float(stats[i, cv2.CC_STAT_AREA]), float(side[i])) for i in keep]
        return out

    def _blobs_near(
        self, gray: np.ndarray, white: float, near: np.ndarray, kinds: tuple[int, ...]
    ) -> list[tuple[int, float, tuple]]:
        """The blobs of the masks of `kinds` of the plate's size round `near` (px) as the whole frame's masks have
        them, each (kind, area, centre), measured in a window round it: a blob of the shrunk frame may be two of the
        full one, or one of the other mask (shrinking dims a plate's thin ring of white below plate_level). The
        window leaves BLOB_MARGIN_PX past the largest plate blob and the adaptive threshold's block on every side,
        so that inside it each filter sees what it sees in the whole frame; a blob nearer an edge of the window
        than that (one that is not the frame's edge) is not taken."""
        height, width = gray.shape
        margin = int(self.plate_px) + BLOB_MARGIN_PX
        half = int(math.ceil(0.9 * self.plate_px)) + margin + 2 * self.search_scale
        x0, y0 = max(int(near[0]) - half, 0), max(int(near[1]) - half, 0)
        x1, y1 = min(int(near[0]) + half + 1, width), min(int(near[1]) + half + 1, height)
        (side_lo, side_hi), (area_lo, area_hi) = PLATE_BOUNDS
        found = []
        for kind, mask in self._masks(np.ascontiguousarray(gray[y0:y1, x0:x1]), white, self.plate_px, kinds):
            count, stats, centroids = _components(mask)
            for i in range(1, count):
                x, y, w, h, area = (int(v) for v in stats[i])
                side, share = max(w, h) / self.plate_px, area / self.plate_px**2
                if not (side_lo <= side <= side_hi and area_lo <= share <= area_hi):
                    continue
                if (x0 > 0 and x < margin) or (y0 > 0 and y < margin):
                    continue
                if (x1 < width and x + w > x1 - x0 - margin) or (y1 < height and y + h > y1 - y0 - margin):
                    continue
                found.append((kind, float(area), (float(centroids[i][0]) + x0, float(centroids[i][1]) + y0)))
        return found

    def _dark_inside(self, gray: np.ndarray, centre, white: float, reach_px: float) -> bool:
        """Whether the frame within reach_px of `centre` (px) holds a pixel under SPECK_DARK of the frame's white, as
        round a marker's black cells, and not on a patch of floor."""
        reach = int(reach_px)
        x, y = int(round(centre[0])), int(round(centre[1]))
        window = gray[max(y - reach, 0) : y + reach + 1, max(x - reach, 0) : x + reach + 1]
        return window.size > 0 and int(window.min()) < SPECK_DARK * white

    def refine_edges(self, gray: np.ndarray, corners: np.ndarray, strict: bool = False) -> np.ndarray | None:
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
        reach = self.config.edge_reach_px + EDGE_CROP_PX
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

    def fit(self, corners: np.ndarray, full_frame: bool = True) -> Detection:
        """The robot's pose from the marker's four corners (4, 2), pixels in the marker's own order."""
        world = self.pinhole.intersect_plane(corners, self.plate_height)[:, :2]
        pose, _, residual = rigid_fit(self.layout, world)
        return Detection(corners=corners, pose=pose, residual_m=residual, full_frame=full_frame)


# The edge fit's crop reaches this far (px) past its profiles, for their bilinear samples.
EDGE_CROP_PX = 2
# Each corner's successor and predecessor round the marker.
NEXT_CORNER, PREVIOUS_CORNER = [1, 2, 3, 0], [3, 0, 1, 2]
# The share of each side left out at either end of the edge fit (measured best of 0.03 / 0.06 / 0.12 on
# the camera bench: 0.12 costs read noise 8 %, 0.03 lets the corners in).
SIDE_MARGIN = 0.06
# A tracked fit may miss the layout by this many times the last decode's misfit (or track_max_residual_m).
TRACK_RESIDUAL_FACTOR = 3.0
# What an edge's profile must show, as shares of the tag's own contrast (from the crop's darkest and brightest
# few per cent: the marker's black and the plate's white), so a dim, vignetted or under-exposed frame reads as
# a bright one: a profile spans MIN_CONTRAST of it; a strict one (tracking) starts below DARK, ends above BRIGHT.
MIN_CONTRAST, DARK, BRIGHT = 0.16, 0.35, 0.67
# The adaptive threshold's constants of the decoder's second passes (OpenCV's first is 7).
FALLBACK_THRESHOLD_CONSTANTS = (10.0, 4.0)
# A plate is a blob of the frame whose side is within these plate widths and its area within these plates'; a
# shrunk frame's blobs are taken more loosely, each then measured at full resolution (PLATE_BOUNDS).
PLATE_BOUNDS = ((0.5, 1.8), (0.08, 3.0))
ROUGH_BOUNDS = ((0.35, 2.2), (0.04, 3.6))
# The search's last try measures the shrunk frame's specks this size (plates) at full resolution: the pieces of a
# plate's ring (0.22 and 0.30 plates across in the frame that prompted it).
SPECK_BOUNDS = ((0.15, 2.2), (0.02, 3.6))
# and decodes only those with a pixel under this share of the frame's white round their centre (the marker's black).
SPECK_DARK = 0.5
# The full-frame search looks for plate blobs in the frame shrunk until a plate spans no fewer than this (px), and
# measures each again at full resolution with this much room (px) past the filters' own reach round it.
SEARCH_PLATE_PX = 12.0
BLOB_MARGIN_PX = 6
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
# Edges blurred past this sigma (px) are found at their steepest point (below it, by their gradient's centroid).
BLURRED_SIGMA_PX = 0.75
# The gradient's centroid is taken within this distance (px) of the half-way crossing.
CENTROID_REACH_PX = 1.5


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


def _components(mask: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """connectedComponentsWithStats' count, stats and centroids: labelled in 16 bits (2.5x faster on these masks),
    in 32 where a mask of specks has more than 16 bits of components."""
    try:
        count, _, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(mask, 8, cv2.CV_16U, cv2.CCL_DEFAULT)
    except cv2.error:
        count, _, stats, centroids = cv2.connectedComponentsWithStats(mask)
    return count, stats, centroids


def _frame_white(gray: np.ndarray, pixels: int) -> float:
    """The frame's white: the grey level that its brightest `pixels` pixels reach."""
    histogram = cv2.calcHist([gray], [0], None, [256], [0, 256]).ravel()  # the counts np.bincount gives, faster
    above = np.cumsum(histogram[::-1])
    return float(255 - np.argmax(above >= pixels))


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
