"""The full-frame search for a tag's plate: bright blobs about the plate's size, found where a frame has no
prediction or the window at the prediction missed (sim/camera/detector.py decodes each in turn)."""

import math
from collections.abc import Iterator

import cv2
import numpy as np

from sim.camera.tag import TagConfig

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


class PlateSearch:
    """Plate blobs in a grey frame, most likely first, for a plate `plate_px` pixels across."""

    def __init__(self, config, tag: TagConfig, plate_px: float) -> None:
        """config: the detector's (DetectorConfig: plate_level, plate_contrast)."""
        self.config = config
        self.plate_px = plate_px
        # The frame's white is the level its brightest pixels reach: a tenth of the plate's white area.
        self.white_pixels = max(4, int(0.1 * plate_px**2 * (1 - (tag.size_m / tag.plate_side_m) ** 2)))
        # The factor the search shrinks the frame by to find the plate's blobs (1: it does not).
        self.scale = max(1, int(plate_px // SEARCH_PLATE_PX))

    def candidates(self, gray: np.ndarray) -> Iterator[np.ndarray]:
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
        if self.scale == 1:
            for kind in (0, 1):
                blobs = self._blobs(gray, white, (0, 0), self.plate_px, PLATE_BOUNDS, (kind,))
                yield from (centre for _, centre, _, _ in blobs)
            return
        k = self.scale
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
        half = int(math.ceil(0.9 * self.plate_px)) + margin + 2 * self.scale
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
