"""The robot on the floor against the paper's kinematics (eq. 1-6) and reduced dynamics (eq. 10)."""

import math

import mujoco
import numpy as np
import pytest
from conftest import scenario_dict

from sim.world.build import build_model
from sim.world.dynamics import eq10_rollout
from sim.world.kinematics import body_velocity, lateral_slip, rolling_residuals
from sim.world.robot import resolve_ids, robot_params
from sim.world.state import sensed_wheel_speeds, true_pose, true_velocity, wheel_torques


@pytest.fixture(scope="module")
def world(request):

    from sim.scenario.parse import parse_scenario

    scenario = parse_scenario(scenario_dict(start={"x": 1.0, "y": 1.5, "theta_deg": 20.0}), "unit.toml")
    model = build_model(scenario.world)
    return model, resolve_ids(model), robot_params(model)


# From rest, a step above about 4.4 V asks the tyres for more than mu * N and the wheels spin:
# the paper's models assume rolling, so the steps here stay below that.


def drive(world, volts_left: float, volts_right: float, seconds: float) -> dict[str, np.ndarray]:
    """Hold constant voltages from rest; per step: pose, world velocity, (left, right) wheel speeds and torques."""
    model, ids, _ = world
    data = mujoco.MjData(model)
    # Let the robot settle onto its wheels and caster first: "from rest" means resting on the floor.
    for _ in range(100):
        mujoco.mj_step(model, data)
    left, right = ids.motors
    data.ctrl[left], data.ctrl[right] = volts_left, volts_right
    log = {"pose": [], "vel": [], "wheels": [], "torques": []}
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_forward(model, data)
        log["pose"].append(true_pose(data, ids))
        log["vel"].append(true_velocity(data, ids))
        log["wheels"].append(sensed_wheel_speeds(data, ids))
        log["torques"].append(wheel_torques(data, ids))
        mujoco.mj_step(model, data)
    return {key: np.array(value) for key, value in log.items()}


def forward_speed(log: dict[str, np.ndarray]) -> np.ndarray:
    theta = log["pose"][:, 2]
    return log["vel"][:, 0] * np.cos(theta) + log["vel"][:, 1] * np.sin(theta)


@pytest.mark.parametrize("volts", [(4.0, 4.0), (2.5, 4.0)], ids=["straight", "arc"])
def test_no_lateral_slip_at_constant_voltage(world, volts):
    """Eq. 1: the axle centre's sideways speed stays under 5 mm/s RMS."""
    log = drive(world, *volts, 2.0)
    slip = lateral_slip(log["vel"][:, 0], log["vel"][:, 1], log["pose"][:, 2])
    assert np.sqrt(np.mean(slip**2)) <= 0.005


@pytest.mark.parametrize("volts", [(4.0, 4.0), (2.5, 4.0)], ids=["straight", "arc"])
def test_body_velocity_matches_eq5_6_from_wheel_speeds(world, volts):
    """Eq. 5-6 from the measured wheel speeds give MuJoCo's v and omega within 2 % once under way."""
    _, _, params = world
    log = drive(world, *volts, 2.0)
    v_model, omega_model = body_velocity(
        log["wheels"][:, 0], log["wheels"][:, 1], params.wheel_radius, params.half_track
    )
    under_way = slice(len(v_model) // 4, None)
    v, omega = forward_speed(log)[under_way], log["vel"][under_way, 2]
    assert np.abs(v - v_model[under_way]).max() <= 0.02 * np.abs(v).max()
    if volts[0] != volts[1]:
        assert np.abs(omega - omega_model[under_way]).max() <= 0.02 * np.abs(omega).max()
    rolling = rolling_residuals(
        log["vel"][:, 0],
        log["vel"][:, 1],
        log["pose"][:, 2],
        log["vel"][:, 2],
        log["wheels"][:, 0],
        log["wheels"][:, 1],
        params.wheel_radius,
        params.half_track,
    )
    assert max(np.sqrt(np.mean(r[under_way] ** 2)) for r in rolling) <= 0.02 * np.abs(v).max()


def test_eq10_predicts_velocities_under_the_same_torques(world):
    """Eq. 10 integrated with MuJoCo's own wheel torques follows v(t), omega(t) within 2 % over 1 s."""
    model, _, params = world
    log = drive(world, 1.5, 3.0, 1.0)
    times = np.arange(len(log["pose"])) * model.opt.timestep
    v_pred, omega_pred = eq10_rollout(params, times, log["torques"][:, 0], log["torques"][:, 1])
    v, omega = forward_speed(log), log["vel"][:, 2]
    assert np.abs(v - v_pred).max() <= 0.02 * np.abs(v).max()
    assert np.abs(omega - omega_pred).max() <= 0.02 * np.abs(omega).max()


def test_turn_in_place_keeps_axle_centre_within_1cm_per_turn(world):
    """Opposite voltages spin the robot about its axle centre: drift <= 1 cm per full turn."""
    log = drive(world, -6.0, 6.0, 4.0)
    turns = np.abs(np.unwrap(log["pose"][:, 2])[-1] - log["pose"][0, 2]) / (2 * math.pi)
    assert turns >= 1.0
    drift = np.hypot(*(log["pose"][:, :2] - log["pose"][0, :2]).T).max()
    assert drift <= 0.01 * turns
