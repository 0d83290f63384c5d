"""The overhead camera: its pinhole model against MuJoCo's render, and tag decoding against ground truth."""

import math

import cv2
import mujoco
import numpy as np
import pytest
from conftest import scenario_dict

from sim.camera.config import CameraConfig
from sim.camera.detector import DetectorConfig, TagDetector, tag_layout
from sim.camera.optics import Optics
from sim.camera.plate_search import _components
from sim.camera.render import OverheadCamera
from sim.control.estimator import EstimatorConfig
from sim.control.frame_velocity import PoseTracker
from sim.scenario.parse import parse_scenario
from sim.world.build import build_model
from sim.world.robot import resolve_ids, robot_params
from sim.world.state import true_pose


class Rig:
    """A scenario's world with its camera and detector, and the robot placed by hand."""

    def __init__(self, **tables) -> None:
        self.scenario = parse_scenario(scenario_dict(**tables), "unit.toml")
        self.model = build_model(self.scenario.world)
        self.data = mujoco.MjData(self.model)
        self.ids = resolve_ids(self.model)
        self.params = robot_params(self.model)
        mujoco.mj_forward(self.model, self.data)
        config = self.scenario.camera
        self.camera = OverheadCamera(self.model, self.data, config)
        self.pinhole = self.camera.truth
        self.detector = TagDetector(self.pinhole, self.scenario.robot.tag, self.params.plate_height, DetectorConfig())

    def place(self, x: float, y: float, theta: float) -> np.ndarray:
        """Put the robot at a pose, standing on the floor, and return the grey frame the camera sees."""
        q = self.ids.qpos_root
        self.data.qpos[q : q + 7] = [x, y, self.params.wheel_radius, math.cos(theta / 2), 0, 0, math.sin(theta / 2)]
        mujoco.mj_forward(self.model, self.data)
        return cv2.cvtColor(self.camera.render(self.data), cv2.COLOR_RGB2GRAY)

    def tag_corners_world(self) -> np.ndarray:
        """The marker's corners (4, 3) on the plate's top surface, from MuJoCo's state."""
        pose = true_pose(self.data, self.ids)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        xy = tag_layout(self.scenario.robot.tag) @ np.array([[c, s], [-s, c]]) + pose[:2]
        return np.column_stack([xy, np.full(4, self.params.plate_height)])


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig()


def poses(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.uniform(0.2, 3.8, count), rng.uniform(0.2, 2.8, count), rng.uniform(-math.pi, math.pi, count)]
    )


def test_projection_lands_where_mujoco_renders(rig):
    """Projected tag corners match the corners found in the rendered frame to a quarter pixel."""
    for x, y, theta in poses(10, 1):
        gray = rig.place(x, y, theta)
        found = rig.detector.detect(gray, (x, y))
        assert found is not None
        assert np.abs(rig.pinhole.project(rig.tag_corners_world()) - found.corners).max() < 0.25


def test_camera_sees_the_whole_arena(rig):
    corners = np.array([[0, 0, 0], [4, 0, 0], [4, 3, 0], [0, 3, 0]], dtype=float)
    uv = rig.pinhole.project(corners)
    assert np.all((uv >= 0) & (uv <= [rig.pinhole.width - 1, rig.pinhole.height - 1]))


def test_decoded_poses_match_ground_truth(rig):
    """Across the arena at 640 x 480: position <= 1 mm RMS, heading <= 0.5 deg RMS, every frame decoded."""
    errors, headings = [], []
    for x, y, theta in poses(40, 2):
        found = rig.detector.detect(rig.place(x, y, theta), (x + 0.02, y - 0.02))
        assert found is not None
        truth = true_pose(rig.data, rig.ids)
        errors.append(np.hypot(*(found.pose[:2] - truth[:2])))
        headings.append((found.pose[2] - truth[2] + math.pi) % (2 * math.pi) - math.pi)
    assert np.sqrt(np.mean(np.square(errors))) <= 0.001
    assert math.degrees(np.sqrt(np.mean(np.square(headings)))) <= 0.5


def test_full_frame_search_finds_the_tag_without_a_prediction(rig):
    found = rig.detector.detect(rig.place(3.1, 0.7, 2.0), None)
    assert found is not None and found.full_frame
    assert found.pose[:2] == pytest.approx([3.1, 0.7], abs=0.002)


def test_out_of_view_frame_is_missing(rig):
    assert rig.detector.detect(rig.place(6.0, 1.5, 0.0), (6.0, 1.5)) is None
    assert rig.detector.detect(rig.place(6.0, 1.5, 0.0), None) is None


def test_wrong_tag_id_is_missing():
    """A robot wearing tag 7 is not the robot the detector looks for (id 0)."""
    rig = Rig(robot={"tag_id": 7})
    detector = TagDetector(
        rig.pinhole, rig.scenario.robot.tag.__class__(id=0), rig.params.plate_height, DetectorConfig()
    )
    gray = rig.place(2.0, 1.5, 0.3)
    assert rig.detector.detect(gray, (2.0, 1.5)) is not None
    assert detector.detect(gray, (2.0, 1.5)) is None


def test_tag_hidden_behind_an_obstacle_in_perspective_is_missing_never_wrong():
    """Moving out from behind a 0.5 m obstacle, away from the camera: missing while hidden, then right."""
    centre = np.array([3.0, 2.0])
    outward = (centre - [2.0, 1.5]) / np.linalg.norm(centre - [2.0, 1.5])
    rig = Rig(obstacles=[{"x": 3.0, "y": 2.0, "radius": 0.15}], sim={"obstacle_height": 0.5})
    outcomes = []
    for distance in np.linspace(0.25, 0.85, 13):
        x, y = centre + distance * outward
        found = rig.detector.detect(rig.place(x, y, 0.5), (x, y))
        outcomes.append(found is not None)
        assert found is None or np.hypot(*(found.pose[:2] - [x, y])) < 0.001
    assert not outcomes[0] and outcomes[-1]


def test_tracker_velocity_matches_constant_motion():
    """Poses along a known arc give back its velocity; a long gap restarts the fit."""
    tracker = PoseTracker(EstimatorConfig(), max_gap_s=0.2)
    v, omega = 0.3, 0.5
    for k in range(6):
        t = k / 30
        theta = omega * t
        estimate = tracker.update(t, np.array([v / omega * math.sin(theta), v / omega * (1 - math.cos(theta)), theta]))
    assert estimate.speed == pytest.approx(v, rel=0.01)
    assert estimate.yaw_rate == pytest.approx(omega, rel=0.01)
    assert np.allclose(tracker.update(2.0, np.zeros(3)).velocity, 0)


def test_decoding_holds_its_figures_under_read_noise(rig):
    """With 6 grey levels of Gaussian read noise: position <= 1 mm RMS, heading <= 0.5 deg RMS, every frame decoded."""
    from sim.camera.noise import SensorNoise

    noise = SensorNoise(6.0, rig.pinhole.height, rig.pinhole.width, np.random.default_rng(3))
    errors, headings = [], []
    for x, y, theta in poses(30, 4):
        found = rig.detector.detect(noise.apply(rig.place(x, y, theta)), (x - 0.01, y + 0.01))
        assert found is not None
        truth = true_pose(rig.data, rig.ids)
        errors.append(np.hypot(*(found.pose[:2] - truth[:2])))
        headings.append(math.remainder(found.pose[2] - truth[2], 2 * math.pi))
    assert np.sqrt(np.mean(np.square(errors))) <= 0.001
    assert math.degrees(np.sqrt(np.mean(np.square(headings)))) <= 0.5


def test_sensor_noise_is_seeded_and_has_its_std():
    from sim.camera.noise import SensorNoise

    frame = np.full((480, 640), 128, dtype=np.uint8)
    a, b = (SensorNoise(4.0, 480, 640, np.random.default_rng(5)).apply(frame) for _ in range(2))
    assert np.array_equal(a, b)
    assert np.std(a.astype(float)) == pytest.approx(4.0, rel=0.05)
    assert SensorNoise(0.0, 480, 640, np.random.default_rng(5)).apply(frame) is frame


def test_a_mask_of_more_components_than_16_bits_hold_is_labelled_in_32():
    """The search labels its masks in 16 bits; a mask of 307 200 isolated specks (1280 x 960 read noise at its
    worst) overflows them, and is labelled in 32 bits instead, every speck counted."""
    specks = np.zeros((960, 1280), np.uint8)
    specks[::2, ::2] = 255
    count, stats, _ = _components(specks)
    assert count == 480 * 640 + 1 and stats[1:, cv2.CC_STAT_AREA].max() == 1
    plate = np.zeros((120, 160), np.uint8)
    plate[30:60, 40:70] = 255
    count, stats, centroids = _components(plate)
    assert count == 2 and stats[1, cv2.CC_STAT_AREA] == 900 and centroids[1].tolist() == [54.5, 44.5]


def test_a_frame_at_half_brightness_decodes_as_a_full_one():
    """No fixed grey levels: the frame scaled to 50 % is found without a prediction, tracked, and gives the same
    pose within 0.1 mm (its grey levels are half as fine: the decoder's own RMS is 0.02 mm)."""
    rig = Rig()
    for x, y, theta in poses(6, seed=11):
        bright = rig.place(x, y, theta)
        dim = (bright.astype(np.float32) * 0.5 + 0.5).astype(np.uint8)
        full, half = rig.detector.detect(bright, None), rig.detector.detect(dim, None)
        assert full is not None and half is not None
        assert np.hypot(*(half.pose[:2] - full.pose[:2])) < 1e-4
        rig.detector.since_decode = 1
        tracked = rig.detector.detect(dim, half.pose)
        assert tracked is not None and tracked.tracked


def test_the_search_finds_a_dim_blurred_tag_at_the_arenas_corners_at_1280_x_960():
    """Through the paper's lens, vignetting and defocus at 1280 x 960, the full-frame search (no prediction) finds
    the tag at the arena's corners, where the lens foreshortens and dims the plate: shrunk for the search, its thin
    ring breaks into specks there (three of these five poses were lost before the search's last, full-resolution
    pass); each within 0.1 mm (measured 0.061-0.079 mm)."""
    paper_lens = [-0.30678, 0.0825017, 0.0028784, -0.00015829, 0.0]
    camera = {"width": 1280, "height": 960, "distortion": paper_lens, "vignetting": 0.35, "defocus_px": 0.75}
    rig = Rig(camera=camera)
    optics = Optics(CameraConfig(**camera))
    assert rig.detector.search_scale > 1
    for x, y, theta in [(3.69, 0.68, 1.97), (3.7, 0.3, 0.8), (0.3, 2.7, -2.4), (3.7, 2.7, 0.78), (0.3, 0.3, 2.3)]:
        found = rig.detector.detect(optics.lens(rig.place(x, y, theta)), None)
        assert found is not None and found.full_frame
        assert math.hypot(found.pose[0] - x, found.pose[1] - y) < 1e-4
    rig.camera.close()
