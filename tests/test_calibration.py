"""The lens and its calibration: OpenCV's distortion model rendered, recovered from a ChArUco board, and used."""

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import CALIBRATION_YAML, scenario_dict
from test_camera import Rig, poses

from sim.camera.board import calibrate_camera
from sim.camera.calibration import CameraCalibration, read_calibration, write_calibration
from sim.camera.detector import DetectorConfig, TagDetector
from sim.camera.lens import FEW_POINTS, distort, fold_radius, to_distorted_pixels, undistort
from sim.loop.decoder import decoder_camera
from sim.scenario.model import ScenarioError
from sim.scenario.parse import SCENARIOS_DIR, load_scenario, parse_scenario
from sim.world.build import board_scene

BARREL = [-0.2, 0.0, 0.0, 0.0, 0.0]


def test_undistort_inverts_distort_inside_the_fold():
    coefficients = np.array([-0.2, 0.03, 0.001, -0.002, 0.0])
    rng = np.random.default_rng(0)
    ideal = rng.uniform(-1, 1, (500, 2)) * min(0.9 * fold_radius(coefficients), 1.0) / math.sqrt(2)
    assert np.abs(undistort(distort(ideal, coefficients), coefficients) - ideal).max() < 1e-9


def test_a_few_points_go_through_the_lens_bit_for_bit_as_many_do():
    """A tag's corners take the lens in floats (numpy's per-call cost on four points): the same bits as the same
    points among many, through a strong lens with every coefficient set."""
    coefficients = np.array([-0.3, 0.08, 0.003, -0.0011, -0.0009])
    K = np.array([[600.0, 0.0, 319.5], [0.0, 601.0, 239.5], [0.0, 0.0, 1.0]])
    many = np.random.default_rng(4).uniform([0, 0], [640, 480], (400, 2))
    whole = to_distorted_pixels(many, K, coefficients)
    for start in range(0, 400, FEW_POINTS):
        few = many[start : start + FEW_POINTS]
        assert np.array_equal(to_distorted_pixels(few, K, coefficients), whole[start : start + FEW_POINTS])
    assert np.array_equal(to_distorted_pixels(many[:1], K, coefficients), whole[:1])


def test_the_distorted_render_puts_the_tag_where_the_lens_model_says():
    """Near the image's corner, where k1 = -0.2 moves the tag tens of pixels, the decoded corners lie on the
    model's projection, and the pose is as accurate as on a pinhole camera."""
    rig = Rig(camera={"distortion": BARREL})
    gray = rig.place(0.35, 0.35, 0.7)
    found = rig.detector.detect(gray, None)
    assert found is not None
    projected = rig.pinhole.project(rig.tag_corners_world())
    assert np.abs(projected - found.corners).max() < 0.3
    assert np.linalg.norm(rig.pinhole.ideal(projected) - projected, axis=1).min() > 15
    assert math.hypot(*(found.pose[:2] - [0.35, 0.35])) < 0.5e-3


def test_a_decoder_not_told_of_the_distortion_is_centimetres_off():
    rig = Rig(camera={"distortion": BARREL})
    pinhole = dataclasses.replace(rig.pinhole, distortion=np.zeros(5))
    untold = TagDetector(pinhole, rig.scenario.robot.tag, rig.params.plate_height, DetectorConfig())
    found = untold.detect(rig.place(0.35, 0.35, 0.7), None)
    assert found is not None and math.hypot(*(found.pose[:2] - [0.35, 0.35])) > 0.02


@pytest.fixture(scope="module")
def barrel():
    scenario = parse_scenario(scenario_dict(camera={"distortion": [-0.2, 0.02, 0.0005, -0.0005, 0.0]}), "unit.toml")
    return (
        scenario,
        calibrate_camera(board_scene(scenario.world), scenario.camera),
        Rig(camera={"distortion": [-0.2, 0.02, 0.0005, -0.0005, 0.0]}),
    )


def test_calibration_recovers_a_known_lens(barrel):
    """The issue's figures: reprojection <= 0.2 px, fx and fy within 0.3 %, k1 within 0.01; the camera's pose
    over the floor within a few millimetres and a milliradian."""
    _, found, rig = barrel
    truth = rig.pinhole
    assert found.views == 24 and found.reprojection_rms_px <= 0.2
    assert abs(found.K[0, 0] / truth.K[0, 0] - 1) < 0.003 and abs(found.K[1, 1] / truth.K[1, 1] - 1) < 0.003
    assert np.abs(found.K[:2, 2] - truth.K[:2, 2]).max() < 1.0
    assert abs(found.distortion[0] - truth.distortion[0]) < 0.01
    assert np.linalg.norm(found.position - truth.position) < 0.003
    assert np.abs(found.rotation - truth.rotation).max() < 1e-3


def test_the_board_calibration_decodes_as_well_as_the_truth(barrel):
    """Decoded with the calibration alone, positions stay within 1 mm RMS of those decoded with the truth."""
    scenario, found, rig = barrel
    believed = TagDetector(found.camera_model(), scenario.robot.tag, rig.params.plate_height, DetectorConfig())
    errors = []
    for x, y, theta in poses(12, seed=4):
        gray = rig.place(x, y, theta)
        ours, theirs = believed.detect(gray, None), rig.detector.detect(gray, None)
        assert ours is not None and theirs is not None
        errors.append(math.hypot(*(ours.pose[:2] - [x, y])))
    assert math.sqrt(np.mean(np.square(errors))) < 1e-3


def test_the_board_belief_is_made_without_mujocos_camera():
    """calibration = "board": the decoder's camera comes from the board's images; the truth is never touched."""

    class Untouchable:
        def __getattr__(self, name):
            raise AssertionError(f"the truth's {name} was read")

    scenario = load_scenario("open", {"camera.calibration": "board", "camera.distortion": BARREL})
    belief = decoder_camera(scenario.world, Untouchable())
    assert belief.source == "board" and belief.reprojection_rms_px < 0.2
    assert belief.model.distortion[0] == pytest.approx(-0.2, abs=0.01)


def test_a_calibration_file_round_trips_and_drives_the_render(tmp_path):
    """A lab's YAML (here with fx != fy and an off-centre principal point) is the camera's model for the render
    and the decoder alike: the tag decodes where it is."""
    rig = Rig()
    K = rig.pinhole.K.copy()
    K[0, 0] *= 1.02
    K[:2, 2] += [6.0, -4.0]
    path = tmp_path / "lab.yaml"
    write_calibration(path, CameraCalibration(K=K, distortion=np.array([-0.1, 0.01, 0, 0, 0]), width=640, height=480))
    back = read_calibration(path)
    assert np.allclose(back.K, K) and not back.has_pose
    lab = Rig(camera={"calibration": str(path)})
    assert np.allclose(lab.pinhole.K, K) and lab.pinhole.distortion[0] == pytest.approx(-0.1)
    found = lab.detector.detect(lab.place(1.2, 0.8, 2.0), None)
    assert found is not None and math.hypot(*(found.pose[:2] - [1.2, 0.8])) < 0.5e-3


@pytest.mark.parametrize(
    "text, says",
    [
        ("not yaml at all {", "not an OpenCV YAML file"),
        ("%YAML:1.0\nimage_width: 640\nimage_height: 480\n", "camera_matrix is missing"),
        (
            "%YAML:1.0\nimage_width: 320\nimage_height: 240\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n"
            "  dt: d\n  data: [400, 0, 160, 0, 400, 120, 0, 0, 1]\ndistortion_coefficients: !!opencv-matrix\n"
            "  rows: 1\n  cols: 5\n  dt: d\n  data: [0, 0, 0, 0, 0]\n",
            "is for 320 x 240 images",
        ),
    ],
)
def test_a_bad_calibration_file_is_bad_input_naming_the_key(tmp_path, text, says):
    path = tmp_path / "camera.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match="camera.calibration") as error:
        parse_scenario(scenario_dict(camera={"calibration": str(path)}), "unit.toml")
    assert says in str(error.value)


def test_diffbot_calibrate_writes_the_yaml_and_prints_the_contracts_json(tmp_path):
    out = tmp_path / "camera.yaml"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim.cli",
            "calibrate",
            "open",
            "--out",
            str(out),
            "--views",
            "12",
            "--set",
            "camera.distortion=[-0.2, 0, 0, 0, 0]",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["views"] == 12 and report["file"] == str(out)
    assert report["reprojection_rms_px"] <= 0.2
    assert abs(report["distortion"][0] - report["truth"]["distortion"][0]) < 0.01
    assert np.allclose(read_calibration(out).K, report["camera_matrix"], atol=1e-3)
    assert not list(tmp_path.glob(".*partial*"))


@pytest.mark.parametrize(
    ("old", "new", "named"),
    [
        (
            "rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]",
            "rows: 2\n   cols: 2\n   dt: d\n   data: [ 500., 0., 0., 500. ]",
            "camera_matrix must be 3 x 3 values, not 4",
        ),
        (
            "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]",
            "camera_matrix:\n   rows: 3\n   cols: 3\n   data: [ 500., 0., 319.5, 0., 500. ]",
            "camera_matrix must be 3 x 3 values, not 5",
        ),
        ("image_width: 640", "image_width: .Inf", "image_width must lie in"),
        ("data: [ 500., 0., 319.5, 0., 500.,", "data: [ 1e-300, 0., 319.5, 0., 500.,", "camera_matrix fx must lie in"),
        ("data: [ 500., 0., 319.5, 0., 500.,", "data: [ 1e300, 0., 319.5, 0., 500.,", "camera_matrix fx must lie in"),
        ("data: [ 0., 0., 0., 0., 0. ]", "data: [ 50., 0., 0., 0., 0. ]", "distortion_coefficients[0] must lie in"),
        ("data: [ 2., 1.5, 3. ]", "data: [ .NaN, 1.5, 3. ]", "camera_position x must lie in"),
        ("data: [ 2., 1.5, 3. ]", "data: [ 2., 1.5, 0.05 ]", "the camera is at or below the tag's plate"),
    ],
)
def test_every_key_of_a_calibration_file_is_checked_as_a_scenarios_own(tmp_path, capsys, old, new, named):
    """Shapes and ranges, each a one-line bad input naming the key (these were internal errors, or accepted)."""
    from sim.cli import main

    assert old in CALIBRATION_YAML
    (tmp_path / "cam.yaml").write_text(CALIBRATION_YAML.replace(old, new))
    scenario = tmp_path / "s.toml"
    scenario.write_text((SCENARIOS_DIR / "open.toml").read_text() + '\n[camera]\ncalibration = "cam.yaml"\n')
    assert main(["plan", str(scenario)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "camera.calibration" in line and named in line and "internal error" not in line, line


def test_the_good_file_those_cases_break_is_good(tmp_path, capsys):
    from sim.cli import main

    (tmp_path / "cam.yaml").write_text(CALIBRATION_YAML)
    scenario = tmp_path / "s.toml"
    scenario.write_text((SCENARIOS_DIR / "open.toml").read_text() + '\n[camera]\ncalibration = "cam.yaml"\n')
    assert main(["plan", str(scenario)]) == 0, capsys.readouterr().err
