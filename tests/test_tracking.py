"""A tracked frame's pattern fitted as a pose on the plate's plane: its geometry against the pinhole model's, its
answer against MuJoCo's truth."""

import math

import numpy as np
import pytest
from test_camera import Rig, poses

from sim.camera.alignment import TagTemplate
from sim.camera.detector import tag_layout
from sim.camera.tracking import PlaneTracker, PlateView
from sim.world.state import true_pose


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig()


def tracker_of(rig: Rig) -> PlaneTracker:
    tag = rig.scenario.robot.tag
    return PlaneTracker(TagTemplate(tag), PlateView(rig.pinhole, rig.params.plate_height, tag_layout(tag)))


def test_a_poses_corners_are_the_pinholes_projection_of_its_layout(rig):
    """ideal_corners(pose) is the camera model's own projection of the marker's corners at that pose, and the
    robot's frame maps to the template's corners by a mirrored similarity (the texture's rows run down)."""
    tracker = tracker_of(rig)
    layout = tag_layout(rig.scenario.robot.tag)
    for x, y, theta in poses(5, 3):
        c, s = math.cos(theta), math.sin(theta)
        world = np.column_stack([layout @ np.array([[c, s], [-s, c]]) + [x, y], np.full(4, rig.params.plate_height)])
        assert np.abs(tracker.plate.ideal_corners(np.array([x, y, theta])) - rig.pinhole.project(world)).max() < 1e-9
    a = tracker.to_template
    assert np.abs(layout @ a.T - (tracker.template.corners - tracker.centre)).max() < 1e-9
    assert np.allclose(a @ a.T, abs(np.linalg.det(a)) * np.eye(2)) and np.linalg.det(a) < 0


def test_the_pattern_turned_and_moved_is_the_pose_the_fit_reports(rig):
    """The pose _pose() gives for a turn phi and a move (tu, tv) of the start's pattern maps every place of the frame
    where that turned and moved pattern puts it (to 1e-9 samples): the turn's sign and the move's frame both hold."""
    tracker = tracker_of(rig)
    rng = np.random.default_rng(5)
    places = np.vstack([rng.uniform(-8, 8, (2, 20)), np.ones(20)])  # cells about the tag's centre
    for x, y, theta in poses(4, 7):
        start = np.array([x, y, theta])
        centre, cell_px = tuple(tracker.plate.ideal_corners(start).mean(axis=0)), 2.7
        phi, tu, tv = rng.normal(0, 0.01), *rng.normal(0, 2.0, 2)
        before = mapped(tracker._homography(start, centre, cell_px), places) - tracker.centre[:, None]
        c, s = math.cos(phi), math.sin(phi)
        expected = np.array([[c, -s], [s, c]]) @ before + np.array([[tu], [tv]]) + tracker.centre[:, None]
        after = mapped(tracker._homography(tracker._pose(start, phi, tu, tv), centre, cell_px), places)
        assert np.abs(after - expected).max() < 1e-9


def mapped(g: np.ndarray, places: np.ndarray) -> np.ndarray:
    """Homogeneous places (3, n) through the homography g (8,): (2, n)."""
    h = np.append(g, 1.0).reshape(3, 3) @ places
    return h[:2] / h[2]


def test_the_fit_finds_the_rendered_pose_from_a_start_off_by_a_third_of_a_pixel(rig):
    """On MuJoCo's frames (640 x 480, cells 2.7 px), from a start 2 mm and 0.5 deg off, the fitted pose lands within
    0.1 mm and 0.05 deg of the truth (measured 0.002-0.025 mm, 0.001-0.029 deg), at the blur a decode of the same
    frame found; a frame with no tag in it gives no fit."""
    tracker = tracker_of(rig)
    detector = rig.detector
    for x, y, theta in poses(8, 13):
        gray = rig.place(x, y, theta)
        assert detector.detect(gray, (x, y)) is not None  # for the blur
        truth = true_pose(rig.data, rig.ids)
        start = truth + np.array([0.002, -0.001, math.radians(0.5)])
        corners, ideal = detector._expected_both(start)
        fitted = tracker.fit(gray, start, corners, ideal, detector.blur_px, iterations=4)
        assert fitted is not None
        assert math.hypot(*(fitted.pose[:2] - truth[:2])) < 1e-4
        assert abs(math.degrees(fitted.pose[2] - truth[2])) < 0.05
        assert np.abs(fitted.ideal - tracker.plate.ideal_corners(fitted.pose)).max() == 0
    blank = np.full_like(gray, 90)
    assert tracker.fit(blank, start, corners, ideal, detector.blur_px, iterations=4) is None
