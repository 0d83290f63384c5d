"""The whole-pattern fit of the tag's corners: against MuJoCo's truth under blur, beside the edge fit it refines."""

import dataclasses
import math

import cv2
import numpy as np
import pytest
from test_camera import Rig, poses

from sim.camera.alignment import TagTemplate
from sim.camera.config import CameraConfig
from sim.camera.detector import TagDetector, tag_layout
from sim.camera.optics import Optics
from sim.camera.tracking import PlaneTracker, PlateView
from sim.camera.windows import window_over


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig()


def corner_errors(rig: Rig, pattern_fit: bool, defocus_px: float, count: int = 12) -> tuple[np.ndarray, list[float]]:
    """Each decoded frame's worst corner error (px) against the projected truth, under a defocus of `defocus_px`;
    and the blur each pattern fit found."""
    optics = Optics(CameraConfig(defocus_px=defocus_px))
    config = dataclasses.replace(rig.detector.config, pattern_fit=pattern_fit)
    detector = TagDetector(rig.pinhole, rig.scenario.robot.tag, rig.params.plate_height, config)
    errors, blurs = [], []
    for x, y, theta in poses(count, 5):
        gray = optics.lens(rig.place(x, y, theta))
        found = detector.detect(gray, (x + 0.01, y))
        assert found is not None
        errors.append(np.abs(found.corners - rig.pinhole.project(rig.tag_corners_world())).max())
        blurs.append(detector.blur_px)
    return np.array(errors), blurs


@pytest.mark.parametrize("defocus_px", [0.75, 1.5])
def test_under_defocus_the_pattern_fit_puts_the_corners_nearer_the_truth_than_the_edges(rig, defocus_px):
    """Defocus at 640 x 480 (cells 2.7 px): the edges lean on their neighbouring cells (measured 0.27 and 0.61 px
    worst-corner RMS); the pattern, which holds them, does not (0.04 and 0.07 px). Its corners are within 0.1 px of
    the truth, and a fifth of the edge fit's error or less."""
    edges, _ = corner_errors(rig, pattern_fit=False, defocus_px=defocus_px)
    pattern, _ = corner_errors(rig, pattern_fit=True, defocus_px=defocus_px)
    assert np.sqrt(np.mean(pattern**2)) < 0.1
    assert np.sqrt(np.mean(pattern**2)) < 0.2 * np.sqrt(np.mean(edges**2))


def test_the_fitted_blur_is_the_lens_and_the_renders_own(rig):
    """The point-spread found for no defocus is the render's own sampling (measured 0.33 px); with the lens's
    Gaussian on top, their root sum of squares (measured 0.80 for 0.75 px, 1.42 for 1.5 px: OpenCV's 8-bit kernel
    is a little narrow)."""
    own, *blurred = (np.median(corner_errors(rig, True, sigma, count=4)[1]) for sigma in (0.0, 0.75, 1.5))
    assert 0.15 < own < 0.5
    for sigma, found in zip((0.75, 1.5), blurred):
        assert found == pytest.approx(math.hypot(sigma, own), abs=0.15)


def test_a_fit_where_no_tag_is_gives_up(rig):
    """Started on bare floor, the fit finds no pattern and returns None (the decoder keeps its own corners)."""
    gray = rig.place(3.0, 1.5, 0.0)
    template = TagTemplate(rig.scenario.robot.tag)
    floor = rig.pinhole.project(rig.tag_corners_world()) + np.array([-250.0, 0.0])
    assert template.align(gray, floor, rig.pinhole, 0.8) is None


def test_the_fit_holds_its_start_from_a_quarter_pixel_off(rig):
    """From corners 0.25 px off in random directions, the fit lands on the same corners as from the decoder's own
    (to 0.01 px): the fit's answer is the frame's, not its start's."""
    template = TagTemplate(rig.scenario.robot.tag)
    rng = np.random.default_rng(3)
    for x, y, theta in poses(5, 9):
        gray = rig.place(x, y, theta)
        truth = rig.pinhole.project(rig.tag_corners_world())
        angles = rng.uniform(-math.pi, math.pi, 4)
        nudged = truth + 0.25 * np.column_stack([np.cos(angles), np.sin(angles)])
        from_truth = template.align(gray, truth, rig.pinhole, 0.8)
        from_nudged = template.align(gray, nudged, rig.pinhole, 0.8)
        assert from_truth is not None and from_nudged is not None
        assert np.abs(from_truth.corners - from_nudged.corners).max() < 0.01
        assert np.abs(from_truth.corners - truth).max() < 0.05


def test_the_blur_found_is_the_frames_not_its_starts_scale(rig):
    """Under defocus 1.5 px, from the true corners shrunk or grown 3 % about their centre (aruco's are a few per cent
    small under defocus), the fit finds the same blur (to 0.02 px) and corners (to 0.01 px): the blur's scale is the
    fitted pattern's. (Taken from the start's corners, the blur came out 1.48 and 1.57 px for 1.52.)"""
    optics = Optics(CameraConfig(defocus_px=1.5))
    template = TagTemplate(rig.scenario.robot.tag)
    for x, y, theta in poses(3, 11):
        gray = optics.lens(rig.place(x, y, theta))
        truth = rig.pinhole.project(rig.tag_corners_world())
        centre = truth.mean(axis=0)
        fits = [
            template.align(gray, centre + scale * (truth - centre), rig.pinhole, 0.8) for scale in (0.97, 1.0, 1.03)
        ]
        assert all(fit is not None for fit in fits)
        assert max(fit.blur_px for fit in fits) - min(fit.blur_px for fit in fits) < 0.02
        assert max(np.abs(fit.corners - fits[1].corners).max() for fit in fits) < 0.01


def test_the_pattern_between_blur_steps_is_the_pattern_blurred_there():
    """The template is blurred in steps of BLUR_STEP_SAMPLES and taken on between them by the heat equation: at the
    steps' midpoints (the farthest from a step) the model is the pattern blurred exactly there, to 0.2 % of its
    contrast (measured 0.03-0.13 % for 1-4 samples: 0.33 px of blur is 1-2 samples), where the nearest step alone is
    1.4-4.5 % off."""
    from sim.camera import alignment
    from sim.scenario.parse import load_scenario

    template = TagTemplate(load_scenario("open").robot.tag)
    rng = np.random.default_rng(5)
    side = template.pattern.shape[0]
    uv = rng.uniform(0.2 * side, 0.8 * side, (2, 4000))
    for sigma in (1.0, 2.0, 4.0):
        between = sigma + alignment.BLUR_STEP_SAMPLES / 2  # samples
        exact = cv2.GaussianBlur(template.pattern, (0, 0), between, borderType=cv2.BORDER_REPLICATE)
        truth = cv2.remap(exact, *uv.astype(np.float32)[:, None], cv2.INTER_LINEAR)[0]
        model = template.sampled(uv, between, 1.0)[0]  # sigma in px at one sample a px
        nearest = template.sampled(uv, alignment._quantised(between), 1.0)[0]
        assert np.abs(model - truth).max() < 0.002
        assert np.abs(nearest - truth).max() > 0.01


def test_a_tracked_frame_lands_on_the_truth_at_the_blur_its_decode_found(rig):
    """Under defocus 1.5 px, a frame decoded and then tracked from a pose 2 mm and 0.5 deg off: tracking fits the
    pattern too, as a pose on the plate's plane at the blur the decode found, and lands within 0.04 px of the truth
    (measured 0.003-0.020 px; the decode's own corners 0.026-0.059 px off, the predicted ones 0.4-0.45 px)."""
    optics = Optics(CameraConfig(defocus_px=1.5))
    detector = TagDetector(rig.pinhole, rig.scenario.robot.tag, rig.params.plate_height, rig.detector.config)
    for x, y, theta in poses(8, 11):
        gray = optics.lens(rig.place(x, y, theta))
        decoded = detector.detect(gray, (x, y))
        tracked = detector.detect(gray, np.array([x + 0.002, y - 0.001, theta + math.radians(0.5)]))
        assert decoded is not None and tracked is not None and tracked.tracked
        assert np.abs(tracked.corners - rig.pinhole.project(rig.tag_corners_world())).max() < 0.04
        assert np.abs(tracked.corners - decoded.corners).max() < 0.1


def test_a_tracked_frame_reads_nothing_past_the_trackers_reach():
    """At 1280 x 960 (cells 5.4 px) and headings round the diagonal, tracking on a frame blanked past
    track_reach_px of the expected corners (what the loop's tag windows hold) gives the full frame's corners exactly:
    the pattern fit reads the white round the marker, further out than the edge fit's crop."""
    rig = Rig(camera={"width": 1280, "height": 960})
    detector = rig.detector
    for x, y, theta in [(1.0, 1.0, math.pi / 4), (2.5, 1.8, -3 * math.pi / 4), (3.2, 0.6, 0.3), (0.6, 2.4, 2.2)]:
        gray = rig.place(x, y, theta)
        assert detector.detect(gray, (x, y)) is not None  # a decode first, for the blur
        predicted = np.array([x + 0.001, y, theta + 0.002])
        window = window_over(detector.expected_corners(predicted), 1280, 960, detector.track_reach_px())
        blanked = np.zeros_like(gray)
        window.crop(blanked)[:] = window.crop(gray)
        full, windowed = detector.detect(gray, predicted), detector.detect(blanked, predicted)
        assert full is not None and full.tracked and windowed is not None and windowed.tracked
        assert np.array_equal(full.corners, windowed.corners)
    rig.camera.close()


def test_a_binned_box_is_each_blocks_mean_at_its_centre(rig):
    """The box a fit reads at binning 2: each value the mean of a 2 x 2 block of the frame, its place the ideal
    place of the block's centre (the unbinned box's places, averaged over the block: exact without a lens)."""
    template = TagTemplate(rig.scenario.robot.tag)
    gray = np.random.default_rng(4).integers(0, 256, (96, 128), dtype=np.uint8)
    corners = np.array([[50.3, 40.2], [71.9, 41.0], [71.1, 62.6], [49.5, 61.8]])
    centre, cell_px = corners.mean(axis=0), 2.7
    local, values = template.box(gray, corners, rig.pinhole, centre, cell_px)
    binned, means = template.box(gray, corners, rig.pinhole, centre, cell_px, binning=2)
    ny, nx = len(np.unique(local[1])), len(np.unique(local[0]))
    ny2, nx2 = len(np.unique(binned[1])), len(np.unique(binned[0]))
    assert (nx2, ny2) == (nx // 2, ny // 2) and binned.shape == (3, nx2 * ny2)
    blocks = values.reshape(ny, nx)[: 2 * ny2, : 2 * nx2].reshape(ny2, 2, nx2, 2).astype(float)
    assert np.array_equal(means, blocks.mean(axis=(1, 3)).ravel().astype(np.float32))
    places = local[:2].reshape(2, ny, nx)[:, : 2 * ny2, : 2 * nx2].reshape(2, ny2, 2, nx2, 2).mean(axis=(2, 4))
    assert np.abs(binned[:2] - places.reshape(2, -1)).max() < 1e-5
    # A plate just past the frame's edge, or far off it, leaves too few blocks: no fit, and no error.
    plate = PlateView(rig.pinhole, rig.params.plate_height, tag_layout(rig.scenario.robot.tag))
    tracker = PlaneTracker(template, plate)
    frame = np.random.default_rng(4).integers(0, 256, (480, 640), dtype=np.uint8)
    for centre_px in ([-25.0, 240.0], [-400.0, -400.0]):
        x, y, _ = rig.pinhole.intersect_plane(np.array([centre_px]), rig.params.plate_height)[0]
        expected, ideal = rig.detector._expected_both(np.array([x, y, 0.3]))
        assert tracker.fit(frame, np.array([x, y, 0.3]), expected, ideal, 0.5, iterations=4, binning=2) is None


def test_at_1280_x_960_a_tracked_frame_reads_blocks_and_keeps_its_corners():
    """At 1280 x 960 (cells 5.4 px) a tracked frame's pattern fit reads the frame in 2 x 2 blocks (a quarter of the
    pixels; a decode still reads them all): tracked from a pose 2 mm and 0.5 deg off, its corners land within 0.05 px
    of the decode's and of the truth (measured 0.014-0.021 px; every pixel read gives 0.003-0.007 px, the
    predicted corners start 0.8 px off)."""
    rig = Rig(camera={"width": 1280, "height": 960})
    detector = rig.detector
    assert detector.track_binning == 2
    for x, y, theta in poses(6, 11):
        gray = rig.place(x, y, theta)
        decoded = detector.detect(gray, (x, y))
        tracked = detector.detect(gray, np.array([x + 0.002, y - 0.001, theta + math.radians(0.5)]))
        assert decoded is not None and tracked is not None and tracked.tracked
        assert np.abs(tracked.corners - decoded.corners).max() < 0.05
        assert np.abs(tracked.corners - rig.pinhole.project(rig.tag_corners_world())).max() < 0.05
    rig.camera.close()


def test_a_shadow_over_half_a_sides_quiet_zone_pulls_the_edges_not_the_pattern(rig):
    """A dark patch over half of one side's white quiet zone, from half a cell out (an obstacle's edge in
    perspective): the edge fit's profiles run into it (measured 0.24 px worst-corner median), the pattern fit reads
    the plate short of it and holds the corners (0.005 px; within 0.05 px on every frame)."""
    config = rig.detector.config
    detectors = [
        TagDetector(
            rig.pinhole, rig.scenario.robot.tag, rig.params.plate_height, dataclasses.replace(config, pattern_fit=fit)
        )
        for fit in (False, True)
    ]
    errors: list[list[float]] = [[], []]
    for k, (x, y, theta) in enumerate(poses(12, 21)):
        gray = rig.place(x, y, theta).copy()
        truth = rig.pinhole.project(rig.tag_corners_world())
        a, b = truth[k % 4], truth[(k + 1) % 4]
        out = (a + b) / 2 - truth.mean(axis=0)
        out *= np.linalg.norm(b - a) / 8 / np.linalg.norm(out)  # a cell, outward
        patch = np.array([a + 2 * out, a + 0.5 * (b - a) + 2 * out, a + 0.5 * (b - a) + 0.5 * out, a + 0.5 * out])
        cv2.fillPoly(gray, [np.round(patch).astype(np.int32)], 60)
        for detector, found_errors in zip(detectors, errors):
            detector.since_decode = 0
            found = detector.detect(gray, (x, y))
            if found is not None:
                found_errors.append(np.abs(found.corners - truth).max())
    edges, pattern = (np.array(e) for e in errors)
    assert len(pattern) >= 10 and len(edges) == len(pattern)
    assert np.median(edges) > 0.1
    assert pattern.max() < 0.05
