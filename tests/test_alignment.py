"""The whole-pattern fit of the tag's corners: against MuJoCo's truth under blur, beside the edge fit it refines."""

import dataclasses
import math

import cv2
import numpy as np
import pytest
from test_camera import Rig, poses

from sim.camera.alignment import TagTemplate
from sim.camera.config import CameraConfig
from sim.camera.detector import TagDetector
from sim.camera.optics import Optics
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


def test_a_tracked_frame_lands_on_the_corners_its_decode_found(rig):
    """Under defocus 1.5 px, a frame decoded and then tracked from a pose 2 mm and 0.5 deg off: tracking fits the
    pattern too, at the blur the decode found, and lands within 0.05 px of the decode's corners (measured 0.01-0.025;
    the edges it starts from are 0.6 px off) and as near the truth."""
    optics = Optics(CameraConfig(defocus_px=1.5))
    detector = TagDetector(rig.pinhole, rig.scenario.robot.tag, rig.params.plate_height, rig.detector.config)
    tracked_frames = 0
    for x, y, theta in poses(8, 11):
        gray = optics.lens(rig.place(x, y, theta))
        decoded = detector.detect(gray, (x, y))
        tracked = detector.detect(gray, np.array([x + 0.002, y - 0.001, theta + math.radians(0.5)]))
        assert decoded is not None and tracked is not None
        if not tracked.tracked:  # the edge fit's strict check gave the frame to a decode (a blurred edge's profile)
            continue
        tracked_frames += 1
        assert np.abs(tracked.corners - decoded.corners).max() < 0.05
        assert np.abs(tracked.corners - rig.pinhole.project(rig.tag_corners_world())).max() < 0.15
    assert tracked_frames >= 6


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


def test_a_shadow_over_half_a_sides_quiet_zone_pulls_the_edges_not_the_pattern(rig):
    """A dark patch over half of one side's white quiet zone, from half a cell out (an obstacle's edge in
    perspective): the edge fit's profiles run into it (measured 0.24 px worst-corner median), the pattern fit reads
    the plate short of it and holds the corners (0.005 px; within 0.05 px on every frame)."""
    config = rig.detector.config
    detectors = [TagDetector(rig.pinhole, rig.scenario.robot.tag, rig.params.plate_height,
                             dataclasses.replace(config, pattern_fit=fit)) for fit in (False, True)]  # fmt: skip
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
