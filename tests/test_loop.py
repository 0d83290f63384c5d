"""The closed loop end to end, the controller on the kinematic model alone, and contact detection."""

import copy
import json
import math

import cv2
import mujoco
import numpy as np
import pytest
import rrd
from conftest import SHORT, scenario_dict, short_scenario

from sim.control.samson import ControllerConfig, PathController, Phase
from sim.loop.experiment import run
from sim.loop.simulation import Simulation
from sim.outputs.figure import DRIVEN_BGR, PLAN_BGR
from sim.scenario.parse import parse_scenario
from sim.world.kinematics import integrate_odometry


def test_short_scenario_reaches_the_goal_pose(short_run):
    """Goal within 1 cm and 2 deg, no contact, cross-track <= 1 cm RMS, every frame decoded."""
    out, summary = short_run
    assert summary["reached_goal"] and not summary["collision"]
    assert summary["final_error"]["position_m"] <= 0.01
    assert summary["final_error"]["heading_deg"] <= 2.0
    assert summary["tracking"]["cross_track_rms_m"] <= 0.01
    assert summary["pose_estimate"]["detected"] >= 0.95 * summary["pose_estimate"]["frames"]
    assert json.loads((out / "summary.json").read_text()) == summary
    figure = cv2.imread(str(out / "plan.png"))
    assert figure.shape == (960, 1280, 3)  # the 640 x 480 frame, twice over
    green = np.abs(figure.astype(int) - DRIVEN_BGR).sum(axis=2) < 30
    assert green.sum() > 100  # the driven path is drawn
    # ... under the plan's line, which shows through it: black pixels with the trail on both sides of them.
    black = np.abs(figure.astype(int) - PLAN_BGR).sum(axis=2) < 60
    inside = black[3:-3, 3:-3] & ((green[:-6, 3:-3] & green[6:, 3:-3]) | (green[3:-3, :-6] & green[3:-3, 6:]))
    assert inside.sum() > 100


def test_the_runs_voltages_replayed_on_bare_physics_end_it_where_the_loop_did():
    """The loop touches the physics only through the motor voltages: replayed step by step on a fresh model, the
    run's voltages put the robot on the loop's final pose to the last bit (the bench's bare-physics baseline)."""
    from sim.world.build import build_model
    from sim.world.robot import resolve_ids
    from sim.world.state import true_pose

    scenario = short_scenario()
    outcome = run(scenario, seed=1).outcome
    assert outcome.voltages.shape == (outcome.steps, 2) and np.abs(outcome.voltages).max() > 1.0
    model = build_model(scenario.world)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ids = resolve_ids(model)
    for left, right in outcome.voltages.tolist():
        data.ctrl[ids.motors[0]], data.ctrl[ids.motors[1]] = left, right
        mujoco.mj_step(model, data)
    assert np.array_equal(true_pose(data, ids), outcome.final_pose)


def test_summary_agrees_with_the_recording(short_run):
    """Frames, cross-track RMS and sim time in summary.json are what run.rrd holds."""
    out, summary = short_run
    path = out / "run.rrd"
    _, cross_track = rrd.scalars(path, "/errors/cross_track")
    assert math.sqrt(np.mean(cross_track**2)) == pytest.approx(summary["tracking"]["cross_track_rms_m"], abs=1e-6)
    _, detected = rrd.scalars(path, "/camera/detected")
    assert len(detected) == summary["pose_estimate"]["frames"]
    assert detected.sum() == summary["pose_estimate"]["detected"]
    steps, _ = rrd.scalars(path, "/motors/left/voltage")
    assert steps[-1] * 0.002 == pytest.approx(summary["sim_time_s"], abs=0.0021)


def unicycle_run(path: np.ndarray, start: np.ndarray, goal_heading: float, seconds: float = 60.0):
    """Drive the controller on the exact unicycle model: (final pose, cross-track samples, phase)."""
    config = ControllerConfig()
    controller = PathController(config)
    controller.reset(path, np.array([*path[-1], goal_heading]))
    pose, dt, errors = start.astype(float), 1.0 / config.rate_hz, []
    for k in range(int(seconds / dt)):
        v, omega = controller.step(pose, k * dt)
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


class StraightAhead:
    """A controller that ignores its path and drives straight ahead at 0.2 m/s, never done."""

    done = False

    def reset(self, path, goal):
        pass

    def step(self, estimate, t):
        return 0.2, 0.0


def test_contact_with_an_obstacle_is_reported():
    """A controller that drives straight into an obstacle the plan goes round: the run ends in collision, near side."""
    scenario = parse_scenario(scenario_dict(obstacles=[{"x": 2.0, "y": 1.5, "radius": 0.2}]), "u.toml")
    result = run(scenario, seed=0, controller=StraightAhead())
    assert result.outcome.status == "collision" and result.summary["collision"] and not result.summary["reached_goal"]
    assert 1.45 < result.outcome.final_pose[0] < 1.75  # stopped at the obstacle's near side, not past it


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


def test_eq12_current_is_the_current_mujocos_dcmotor_draws(make_scenario):
    """With L_a = 0 the loop's current, eq. 12's (V - K_t phi_dot) / R_a, is the torque MuJoCo applies over K_t."""
    scenario = make_scenario(**{**SHORT, "motors": {"model": "eq12"}})
    simulation = Simulation(scenario)
    simulation.reset(1)
    model, data = simulation.model, simulation.data
    compared = []
    for _ in range(150):
        simulation.step()
        probe = copy.copy(data)
        mujoco.mj_forward(model, probe)
        for wheel, actuator in enumerate(simulation.ids.motors):
            speed = float(probe.sensordata[simulation.ids.wheel_speeds[wheel]])
            applied = probe.actuator_force[actuator] / simulation.motors[wheel].motor_constant
            compared.append((simulation.lane.current(wheel, speed), applied))
    simulation.close()
    ours, mujocos = np.array(compared).T
    assert np.abs(mujocos).max() > 0.1  # the motors worked
    assert ours == pytest.approx(mujocos, abs=1e-9)


def test_start_on_the_goal_only_turns_to_the_goal_heading():
    """A path of no length: the controller skips following and turns in place to the goal heading."""
    pose, errors, phase = unicycle_run(np.array([[1.0, 1.0], [1.0, 1.0]]), np.array([1.0, 1.0, 0.0]), math.radians(170))
    assert phase is Phase.DONE and len(errors) == 0
    assert np.hypot(*(pose[:2] - [1.0, 1.0])) < 1e-9
    assert abs(math.remainder(pose[2] - math.radians(170), 2 * math.pi)) <= math.radians(0.5)


def test_the_position_spread_is_the_root_of_the_position_blocks_larger_eigenvalue():
    from sim.outputs.recording import position_spread

    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.normal(size=(3, 3))
        covariance = a @ a.T
        expected = math.sqrt(np.linalg.eigvalsh(covariance[:2, :2]).max())
        assert position_spread(covariance) == pytest.approx(expected, rel=1e-12)
    assert position_spread(np.diag([4e-6, 1e-6, 1.0])) == pytest.approx(2e-3, rel=1e-12)
    assert position_spread(None) is None


def test_a_controller_set_to_cruise_slowly_is_given_the_time_it_needs():
    """0.72 m at 0.02 m/s (in range) takes 36 s and more; the run is allowed twice that, not the 19 s of the
    configured 6 s a metre, and reaches its goal."""
    goal = {"x": 1.72, "y": 1.5, "theta_deg": 0.0}
    summary = run(parse_scenario(scenario_dict(goal=goal, controller={"cruise_speed": 0.02}), "slow.toml")).summary
    assert summary["reached_goal"] and summary["sim_time_s"] > 15.0 + 6.0 * 0.72, summary["status"]
