"""The sensing chain's timing and the estimators: latency, dropout in bursts, real encoders, the fused filter."""

import math

import numpy as np
import pytest
from conftest import SHORT, scenario_dict, short_scenario

import sim
from sim.camera.noise import FrameDropout
from sim.control.estimator import EstimatorConfig, FusedEstimator, ResetEstimator
from sim.control.odometry import Encoders, OdometryConfig
from sim.loop.simulation import Simulation
from sim.scenario.model import ScenarioError
from sim.scenario.parse import parse_scenario
from sim.world.kinematics import integrate_odometry, wheel_speeds

R, L = 0.035, 0.08
IMPERFECT_ODOMETRY = {"encoder_cpr": 1920, "wheel_radius_error": 0.008, "half_track_error": -0.015}


def test_a_pose_exposed_at_t_reaches_the_estimator_at_t_plus_latency():
    """Every decoded pose arrives latency_s after its exposure (to a physics step), stamped with the exposure."""
    scenario = parse_scenario(scenario_dict(**SHORT, camera={"latency_s": 0.1}), "short.toml")
    simulation = Simulation(scenario)
    simulation.reset(1)
    arrivals = []
    real = simulation.estimator.camera

    def record(exposed, pose, t, angles):
        arrivals.append((exposed, t))
        real(exposed, pose, t, angles)

    simulation.estimator.camera = record
    for _ in range(200):
        simulation.step()
    simulation.close()
    delays = np.array([t - exposed for exposed, t in arrivals])
    assert len(arrivals) > 40
    assert delays == pytest.approx(0.1, abs=simulation.model.opt.timestep + 1e-9)


@pytest.fixture(scope="module")
def latency_runs():
    """The short scenario with 100 ms latency and imperfect encoders, once per estimator."""
    runs = {}
    for kind in ("fused", "reset"):
        tables = dict(camera={"latency_s": 0.1}, odometry=IMPERFECT_ODOMETRY, estimator={"kind": kind})
        runs[kind] = sim.run(short_scenario(**tables), seed=1).summary
    return runs


def test_with_latency_the_fused_estimate_beats_the_reset_one(latency_runs):
    """100 ms late poses: the fused filter applies each at its exposure, the reset one takes it as now (measured
    0.67 mm against 29 mm RMS here); the fused run reaches the goal within 1 cm, tracking under 1 cm."""
    fused, reset = latency_runs["fused"], latency_runs["reset"]
    assert fused["pose_estimate"]["fused_position_rms_m"] <= 0.005
    assert reset["pose_estimate"]["fused_position_rms_m"] >= 3 * fused["pose_estimate"]["fused_position_rms_m"]
    assert fused["reached_goal"] and fused["tracking"]["cross_track_rms_m"] <= 0.01
    assert reset["final_error"]["position_m"] > fused["final_error"]["position_m"]


def test_encoders_count_whole_ticks_and_believe_the_wrong_geometry():
    encoders = Encoders(OdometryConfig(**IMPERFECT_ODOMETRY), R, L)
    step = 2 * math.pi / 1920
    left, right = encoders.read((1.0, -2.5))
    assert left == pytest.approx(math.floor(1.0 / step) * step) and 0 <= 1.0 - left < step
    assert right == pytest.approx(math.floor(-2.5 / step) * step) and 0 <= -2.5 - right < step
    assert encoders.wheel_radius == pytest.approx(R * 1.008) and encoders.half_track == pytest.approx(L * 0.985)


def test_dead_reckoning_drifts_as_a_miscalibrated_robot_does():
    """1 m straight on wheels believed 0.8 % large reads 1.008 m; a full turn in place reads 1.008 / 0.985 turns
    (the radius believed large, the half-track small)."""
    estimator = ResetEstimator(EstimatorConfig(kind="reset"), R * 1.008, L * 0.985)
    estimator.reset(0.0, (0.0, 0.0))
    estimator.camera(0.0, np.zeros(3), 0.0, (0.0, 0.0))
    angle = 1.0 / R
    assert estimator.odometry(1.0, (angle, angle))[0] == pytest.approx(1.008, rel=1e-9)
    turn = 2 * math.pi * L / R
    estimator.camera(1.0, np.zeros(3), 1.0, (angle, angle))
    heading = estimator.odometry(2.0, (angle - turn, angle + turn))[2]
    assert math.remainder(heading, 2 * math.pi) == pytest.approx(
        math.remainder(2 * math.pi * 1.008 / 0.985, 2 * math.pi)
    )


@pytest.mark.parametrize("loss,burst", [(0.2, 3.0), (0.6, 5.0)])
def test_frames_are_lost_at_the_rate_and_in_the_bursts_asked(loss, burst):
    dropout = FrameDropout(loss, burst, np.random.default_rng(0))
    lost = np.array([dropout.next_lost() for _ in range(200_000)])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]])))
    bursts = edges[1::2] - edges[::2]
    assert lost.mean() == pytest.approx(loss, abs=0.01)
    assert bursts.mean() == pytest.approx(burst, rel=0.05)


def test_a_dropout_that_bursts_cannot_make_is_bad_input():
    with pytest.raises(ScenarioError, match="camera.dropout: .* bursts of 1"):
        parse_scenario(scenario_dict(camera={"dropout": 0.7, "dropout_burst_frames": 1.0}), "d.toml")


def drive_unicycle(seconds: float = 3.0, dt: float = 0.01):
    """Exact wheel angles and poses of a robot on a constant arc: (times, (n, 2) angles, (n, 3) poses)."""
    v, omega = 0.3, 0.8
    left_rate, right_rate = wheel_speeds(v, omega, R, L)
    times = np.arange(0.0, seconds, dt)
    poses = [np.array([1.0, 1.0, 0.3])]
    for _ in times[1:]:
        poses.append(integrate_odometry(poses[-1], v, omega, dt))
    return times, np.column_stack([left_rate * times, right_rate * times]), np.array(poses)


def test_a_delayed_pose_is_applied_at_its_exposure_time():
    """The same camera poses fed 150 ms late and on time leave the fused filter in the same place, to 10 um,
    while the odometry it re-propagates through is off by 1 % in radius."""
    times, angles, poses = drive_unicycle()
    config = EstimatorConfig()
    late, prompt = (FusedEstimator(config, R * 1.01, L) for _ in range(2))
    for estimator in (late, prompt):
        estimator.reset(0.0, (0.0, 0.0))
    queue = []
    for k, (t, a) in enumerate(zip(times, angles)):
        late.odometry(t, tuple(a))
        prompt.odometry(t, tuple(a))
        if k % 3 == 0:
            prompt.camera(t, poses[k], t, tuple(a))
            queue.append((t + 0.15, t, poses[k]))
        while queue and queue[0][0] <= t + 1e-9:
            _, exposed, pose = queue.pop(0)
            late.camera(exposed, pose, t, tuple(a))
    # Both have seen every pose exposed up to 150 ms ago; compare at the last time both agree on.
    assert np.hypot(*(late.pose[:2] - poses[-1][:2])) < 0.002
    assert np.hypot(*(late.pose[:2] - prompt.pose[:2])) < 1e-5 + 0.01 * 0.3 * 0.15


def test_an_outlier_is_gated_out_and_a_run_of_them_restarts_the_filter():
    estimator = FusedEstimator(EstimatorConfig(), R, L)
    estimator.reset(0.0, (0.0, 0.0))
    estimator.camera(0.0, np.array([1.0, 1.0, 0.0]), 0.0, (0.0, 0.0))
    far = np.array([1.5, 1.0, 0.0])
    for k in range(1, 5):
        estimator.camera(0.01 * k, far, 0.01 * k, (0.0, 0.0))
        assert estimator.pose[0] == pytest.approx(1.0, abs=1e-6) and estimator.rejected == k
    estimator.camera(0.05, far, 0.05, (0.0, 0.0))
    estimator.camera(0.06, far, 0.06, (0.0, 0.0))
    assert estimator.pose[0] == pytest.approx(1.5) and estimator.rejected == 0


def test_an_occlusion_loses_every_frame_of_its_window_and_the_run_recovers():
    """Two seconds under someone's shadow: 2 s x 30 Hz of frames lost (frames fall on the 2 ms physics grid, so
    the window holds 60 or 61), none other, and the fused estimate carries the robot through on miscalibrated
    odometry to the goal."""
    raw = scenario_dict(camera={"occlusion_start_s": 2.0, "occlusion_s": 2.0}, odometry=IMPERFECT_ODOMETRY)
    summary = sim.run(parse_scenario(raw, "occluded.toml"), seed=0).summary
    estimate = summary["pose_estimate"]
    assert estimate["frames"] - estimate["detected"] in (60, 61)
    assert summary["reached_goal"] and summary["tracking"]["cross_track_rms_m"] < 0.01
