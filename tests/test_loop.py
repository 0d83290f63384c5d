"""The closed loop end to end, the controller on the kinematic model alone, and contact detection."""

import json
import math

import numpy as np
import pytest
import rrd
from conftest import SHORT, scenario_dict

from planner.pso_planner import Plan
from sim.controller import ControllerConfig, PathController, Phase
from sim.kinematics import integrate_odometry
from sim.loop import ClosedLoop
from sim.recording import RunLog, close_recording, open_recording
from sim.robot import robot_params
from sim.scenario import parse_scenario
from sim.world import build_model


def test_short_scenario_reaches_the_goal_pose(short_run):
    """Goal within 1 cm and 2 deg, no contact, cross-track <= 1 cm RMS, every frame decoded."""
    out, summary = short_run
    assert summary["reached_goal"] and not summary["collision"]
    assert summary["final_error"]["position_m"] <= 0.01
    assert summary["final_error"]["heading_deg"] <= 2.0
    assert summary["tracking"]["cross_track_rms_m"] <= 0.01
    assert summary["pose_estimate"]["detected"] >= 0.95 * summary["pose_estimate"]["frames"]
    assert json.loads((out / "summary.json").read_text()) == summary
    assert (out / "plan.png").stat().st_size > 0


def test_summary_agrees_with_the_recording(short_run):
    """Frames, cross-track RMS and sim time in summary.json are what run.rrd holds."""
    out, summary = short_run
    path = out / "run.rrd"
    rows = rrd.temporal_rows(path)
    assert rows["/world/camera/image"] == summary["pose_estimate"]["frames"]
    _, cross_track = rrd.scalars(path, "/errors/cross_track")
    assert math.sqrt(np.mean(cross_track**2)) == pytest.approx(summary["tracking"]["cross_track_rms_m"], abs=1e-6)
    _, detected = rrd.scalars(path, "/camera/detected")
    assert detected.sum() == summary["pose_estimate"]["detected"]
    steps, _ = rrd.scalars(path, "/motors/left/voltage")
    assert steps[-1] * 0.002 == pytest.approx(summary["sim_time_s"], abs=0.0021)


def unicycle_run(path: np.ndarray, start: np.ndarray, goal_heading: float, seconds: float = 60.0):
    """Drive the controller on the exact unicycle model: (final pose, cross-track samples, phase)."""
    config = ControllerConfig()
    controller = PathController(config, path, goal_heading)
    pose, dt, errors = start.astype(float), 1.0 / config.rate_hz, []
    for _ in range(int(seconds / dt)):
        v, omega = controller.step(pose, dt)
        if controller.phase is Phase.TRACK:
            errors.append(controller.cross_track)
        if controller.phase is Phase.DONE:
            break
        pose = integrate_odometry(pose, v, omega, dt)
    return pose, np.array(errors), controller.phase


def test_controller_on_the_kinematic_model_tracks_an_arc_and_ends_at_the_goal_pose():
    """A quarter circle of 0.5 m radius from a start facing away: align, track, stop, turn to the goal heading."""
    angles = np.linspace(-math.pi / 2, 0.0, 200)
    path = np.column_stack([1.0 + 0.5 * np.cos(angles), 1.0 + 0.5 * np.sin(angles) + 0.5])
    pose, errors, phase = unicycle_run(path, np.array([*path[0], math.pi]), goal_heading=math.radians(120))
    assert phase is Phase.DONE
    assert np.hypot(*(pose[:2] - path[-1])) <= 0.004
    assert abs(math.remainder(pose[2] - math.radians(120), 2 * math.pi)) <= math.radians(0.5)
    assert np.sqrt(np.mean(errors**2)) <= 0.002


def test_contact_with_an_obstacle_is_reported(tmp_path):
    """A plan straight through an obstacle (no planner involved) ends the run with collision = true."""
    scenario = parse_scenario(scenario_dict(obstacles=[{"x": 2.0, "y": 1.5, "radius": 0.2}]), "u.toml")
    model = build_model(scenario)
    path = np.column_stack([np.linspace(1.0, 3.0, 101), np.full(101, 1.5)])
    plan = Plan(
        path=path,
        length=2.0,
        inflation=0.0,
        plan_time_s=0.0,
        iterations=0,
        evaluations=0,
        cost_history=np.zeros(1),
        swarm=np.zeros((1, 1, 2, 2)),
    )
    rec = open_recording(str(tmp_path / "run.rrd"), "collide", 0)
    try:
        loop = ClosedLoop(scenario, model, robot_params(model), plan, RunLog(rec), np.random.default_rng(0))
        outcome = loop.run(progress=False)
    finally:
        close_recording(rec)
    assert outcome.collision and not outcome.reached_goal
    assert 1.45 < outcome.final_pose[0] < 1.75  # stopped at the obstacle's near side, not past it


def test_velocity_from_successive_frames_follows_the_truth(short_run):
    """The TUIO-style velocity (quadratic fit over five frames) against MuJoCo's: <= 10 mm/s and 5 deg/s RMS."""
    out, _ = short_run
    path = out / "run.rrd"
    _, speed = rrd.scalars(path, "/estimate/speed")
    _, true_speed = rrd.scalars(path, "/estimate/true_speed")
    _, yaw_rate = rrd.scalars(path, "/estimate/yaw_rate")
    _, true_yaw_rate = rrd.scalars(path, "/estimate/true_yaw_rate")
    assert len(speed) > 100 and np.abs(true_speed).max() > 0.2
    assert np.sqrt(np.mean((speed - true_speed) ** 2)) <= 0.010
    assert math.degrees(np.sqrt(np.mean((yaw_rate - true_yaw_rate) ** 2))) <= 5.0


def test_eq12_motors_log_the_algebraic_current(tmp_path):
    """With L_a = 0 there is no current state: the log carries eq. 12's (V - K_t phi_dot) / R_a, finite throughout."""
    from sim.motor import motor_params
    from sim.run import run_scenario

    scenario = parse_scenario(scenario_dict(**{**SHORT, "motors": {"model": "eq12"}}), "short.toml")
    summary = run_scenario(scenario, str(tmp_path), seed=1, progress=False)
    assert summary["reached_goal"]
    motor = motor_params(build_model(scenario), 0)
    path = tmp_path / "run.rrd"
    _, current = rrd.scalars(path, "/motors/left/current")
    _, volts = rrd.scalars(path, "/motors/left/voltage")
    _, speed = rrd.scalars(path, "/motors/left/speed")
    assert np.isfinite(current).all() and np.abs(current).max() > 0.1
    assert current == pytest.approx((volts - motor.torque_constant * speed) / motor.resistance, abs=1e-9)


def test_start_on_the_goal_only_turns_to_the_goal_heading():
    """A path of no length: the controller skips following and turns in place to the goal heading."""
    pose, errors, phase = unicycle_run(np.array([[1.0, 1.0], [1.0, 1.0]]), np.array([1.0, 1.0, 0.0]), math.radians(170))
    assert phase is Phase.DONE and len(errors) == 0
    assert np.hypot(*(pose[:2] - [1.0, 1.0])) < 1e-9
    assert abs(math.remainder(pose[2] - math.radians(170), 2 * math.pi)) <= math.radians(0.5)
