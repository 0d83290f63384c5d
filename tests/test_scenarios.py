"""Every shipped scenario, end to end and headless, meets its [expect] table: `diffbot suite models/scenarios`."""

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from sim.loop.experiment import run
from sim.scenario.parse import SCENARIOS_DIR

SHIPPED = sorted(path.stem for path in SCENARIOS_DIR.glob("*.toml"))
REQUIRED = {"paper", "cluttered", "narrow_gap", "behind_wall", "reverse_heading", "near_boundary", "open"}
DIFFBOT = [sys.executable, "-m", "sim.cli"]


def test_the_contract_scenarios_are_shipped():
    assert REQUIRED <= set(SHIPPED)


def test_the_suite_of_shipped_scenarios_passes(tmp_path):
    """diffbot suite models/scenarios exits 0 and its JUnit XML holds one passing testcase per scenario."""
    junit = tmp_path / "suite.xml"
    result = subprocess.run(
        [*DIFFBOT, "suite", str(SCENARIOS_DIR), "--jobs", "2", "--junit", str(junit)], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stdout + result.stderr
    cases = ET.parse(junit).getroot().findall(".//testcase")
    assert sorted(case.get("classname").removeprefix("diffbot.") for case in cases) == SHIPPED
    assert not ET.parse(junit).getroot().findall(".//failure")


def test_an_unmet_expectation_fails_the_suite_naming_it_and_its_value(tmp_path):
    text = (
        (SCENARIOS_DIR / "open.toml").read_text().replace("final_position_m_max = 0.01", "final_position_m_max = 1e-5")
    )
    (tmp_path / "strict.toml").write_text(text)
    junit = tmp_path / "suite.xml"
    result = subprocess.run(
        [*DIFFBOT, "suite", str(tmp_path), "--seeds", "1", "--junit", str(junit)], capture_output=True, text=True
    )
    assert result.returncode == 1
    assert "FAIL" in result.stdout and "final_position_m 0.00" in result.stdout and "> max 1e-05" in result.stdout
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("diffbot: 1 of 1 runs did not meet their [expect] table") and "final_position_m" in last
    failures = ET.parse(junit).getroot().findall(".//failure")
    assert len(failures) == 1 and all("final_position_m" in f.get("message") for f in failures)


def test_paper_and_paper_ideal_are_one_world_seen_through_two_chains():
    """`paper` carries the paper's sensing chain, each value sourced in the file; `paper_ideal` the same world
    with the ideal camera and exact encoders."""
    import dataclasses
    import re

    from sim.camera.config import CameraConfig
    from sim.control.odometry import OdometryConfig
    from sim.scenario.parse import load_scenario

    paper, ideal = load_scenario("paper"), load_scenario("paper_ideal")
    same = ("name", "source", "camera", "odometry")
    for field in dataclasses.fields(paper):
        if field.name not in same:
            theirs, ours = getattr(paper, field.name), getattr(ideal, field.name)
            if field.name == "expect":  # the share of frames decoded is the chain's: paper's camera drops 5 % of them
                assert theirs.detected_fraction_min < ours.detected_fraction_min
                theirs = dataclasses.replace(theirs, detected_fraction_min=ours.detected_fraction_min)
            assert theirs == ours, field.name
    assert ideal.camera == CameraConfig() and ideal.odometry == OdometryConfig()
    chain = ("latency_s", "exposure_s", "dropout", "distortion", "defocus_px", "vignetting", "noise_std")
    assert all(getattr(paper.camera, key) != getattr(CameraConfig(), key) for key in chain)
    assert paper.camera.calibration == "board" and paper.odometry.encoder_cpr == 1920
    # Every value set in paper's [camera] and [odometry] follows a comment that says where it comes from.
    lines = (SCENARIOS_DIR / "paper.toml").read_text().splitlines()
    first, last = lines.index("[camera]"), lines.index("[expect]")
    comment, previous = None, ""
    for line in lines[first:last]:
        if line.startswith("#"):
            comment = line if not previous.startswith("#") else comment
        elif re.match(r"\w+ = ", line):
            assert comment and re.match(r"# (cited|derived|assumed)", comment), line
        else:
            comment = None
        previous = line


@pytest.mark.parametrize(
    "args,message", [(["--seeds", "5-2"], "range is empty"), (["--seeds", "x"], "--seeds"), ([], "no scenario")]
)
def test_suite_bad_input_is_exit_2_before_any_run(cli, tmp_path, args, message):
    (tmp_path / "empty").mkdir()
    code, _, stderr = cli("suite", str(tmp_path / "empty"), *args)
    assert code == 2 and message in stderr.strip().splitlines()[-1]


@pytest.mark.slow
@pytest.mark.parametrize("index", range(0, 18, 3))
def test_random_scenario_reaches_its_goal_pose(index, tmp_path):
    """The planner benchmark's random scenarios (4-16 obstacles), end to end: the same figures. `pytest -m slow`."""
    from sim.experiments.random_scenarios import benchmark_scenarios
    from sim.loop.planning import default_robot

    scenario = benchmark_scenarios(default_robot())[index]
    summary = run(scenario, seed=0, out=tmp_path).summary
    assert summary["reached_goal"] and not summary["collision"]
    assert summary["final_error"]["position_m"] <= 0.01
    assert summary["final_error"]["heading_deg"] <= 2.0
    assert summary["tracking"]["cross_track_rms_m"] <= 0.01


# Issue 12's closed loop with every imperfection at once: the camera chain, a lens calibrated from the board,
# and encoders that count and believe the wheels wrongly.
EVERYTHING = {
    "camera.latency_s": 0.1,
    "camera.exposure_s": 0.02,
    "camera.dropout": 0.2,
    "camera.dropout_burst_frames": 3.0,
    "camera.distortion": [-0.2, 0.0, 0.0, 0.0, 0.0],
    "camera.calibration": "board",
    "camera.defocus_px": 0.8,
    "camera.vignetting": 0.35,
    "camera.stream_jpeg_quality": 75,
    "camera.noise_std": 4.0,
    "odometry.encoder_cpr": 1920,
    "odometry.wheel_radius_error": 0.008,
    "odometry.half_track_error": -0.015,
}


# In a world that moves each replan's path starts from the estimate, so the estimate's error under all of it enters
# the cross-track at every replan: `patrol` measures 11.6 mm.
MOVING_CROSS_TRACK_RMS_M = 0.015
# A fleet's robots replan round each other often, and a replan that turns the path sharply is tracked from where
# the robot has braked to (no harder than its tyres carry): four_cross measures 6-18 mm.
FLEET_CROSS_TRACK_RMS_M = 0.025


def _meets_the_realistic_figures(summary: dict, moving: bool = False, fleet: bool = False) -> None:
    assert summary["reached_goal"] and not summary["collision"]
    assert summary["min_clearance_m"] is None or summary["min_clearance_m"] >= 0.0  # None: no obstacle
    assert summary["final_error"]["position_m"] <= 0.01 and summary["final_error"]["heading_deg"] <= 2.0
    bound = FLEET_CROSS_TRACK_RMS_M if fleet else MOVING_CROSS_TRACK_RMS_M if moving else 0.01
    assert summary["tracking"]["cross_track_rms_m"] <= bound
    assert summary["pose_estimate"]["fused_position_rms_m"] <= 0.005
    assert summary["calibration"]["source"] == "board" and summary["calibration"]["reprojection_rms_px"] <= 0.2


def test_the_paper_scenario_copes_with_every_imperfection_at_once():
    """Goal within 1 cm / 2 deg, no collision, cross-track <= 1 cm RMS, fused estimate <= 5 mm RMS."""
    from sim.scenario.parse import load_scenario

    _meets_the_realistic_figures(run(load_scenario("paper", EVERYTHING), seed=0).summary)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(set(SHIPPED) - {"paper"}))
def test_every_shipped_scenario_copes_with_every_imperfection_at_once(name):
    from sim.scenario.parse import load_scenario

    scenario = load_scenario(name, EVERYTHING)
    summary = run(scenario, seed=0).summary
    if not scenario.is_fleet:
        _meets_the_realistic_figures(summary, moving=scenario.dynamic)
        return
    assert summary["reached_goal"] and not summary["collision"] and summary["min_separation_m"] > 0.0
    for robot in summary["robots"]:  # each replans round the others from its estimate, as in a world that moves
        _meets_the_realistic_figures({**robot, "calibration": summary["calibration"]}, moving=True, fleet=True)


# The random scenarios that once defeated the full-frame search (a tag by the fold's black corner).
HARD_STARTS = (3, 9)


@pytest.mark.parametrize("which", [HARD_STARTS, pytest.param(None, marks=pytest.mark.slow)], ids=["hard", "all"])
def test_every_random_start_is_found_without_a_prediction_through_every_imperfection(which):
    """The full-frame search, on the first frame of the planner benchmark's random scenarios (all 18 with `-m slow`)
    with the whole camera chain."""
    import dataclasses

    from sim.camera.detector import TagDetector
    from sim.camera.noise import SensorNoise
    from sim.camera.optics import Optics
    from sim.experiments.random_scenarios import benchmark_scenarios
    from sim.loop.planning import default_robot
    from sim.loop.simulation import Simulation
    from sim.scenario.parse import load_scenario

    chain = load_scenario("paper", EVERYTHING).camera
    scenarios = benchmark_scenarios(default_robot())
    for scenario in scenarios if which is None else [scenarios[i] for i in which]:
        simulation = Simulation(dataclasses.replace(scenario, camera=chain))
        try:
            noise = SensorNoise(chain.noise_std, chain.height, chain.width, np.random.default_rng(0))
            gray = Optics(chain).deliver(simulation.camera.render(simulation.data), noise)
            camera, tag = simulation.decoder_camera.model, scenario.robot.tag
            found = TagDetector(camera, tag, simulation.robot.plate_height, scenario.detector).detect(gray, None)
            assert found is not None, scenario.name
            assert np.hypot(found.pose[0] - scenario.start.x, found.pose[1] - scenario.start.y) < 2e-3
        finally:
            simulation.close()
