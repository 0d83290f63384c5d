"""The wheel-speed PI loop on MuJoCo's motors: settles on its setpoint, never exceeds the supply, does not wind up."""

import mujoco
import numpy as np
import pytest
from conftest import lifted_robot, scenario_dict

from sim.control.wheel_pi import WheelControlConfig, WheelSpeedPI
from sim.scenario.parse import parse_scenario
from sim.world.build import build_model
from sim.world.motor import motor_params
from sim.world.robot import resolve_ids
from sim.world.state import sensed_wheel_speeds


def run_pi(model: mujoco.MjModel, setpoints: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Hold each (seconds, rad/s) setpoint on both wheels in turn; per step (left, right) speeds and voltages."""
    ids = resolve_ids(model)
    data = mujoco.MjData(model)
    loops = [WheelSpeedPI(WheelControlConfig(), motor_params(model, a)) for a in ids.motors]
    dt = model.opt.timestep
    speeds, volts = [], []
    for seconds, target in setpoints:
        for _ in range(int(round(seconds / dt))):
            left, right = sensed_wheel_speeds(data, ids)
            for loop, actuator, measured in zip(loops, ids.motors, (left, right)):
                data.ctrl[actuator] = loop.step(target, measured, dt)
            mujoco.mj_step(model, data)
            speeds.append(sensed_wheel_speeds(data, ids))
            volts.append((data.ctrl[ids.motors[0]], data.ctrl[ids.motors[1]]))
    return np.array(speeds), np.array(volts)


@pytest.fixture(scope="module")
def floor_model() -> mujoco.MjModel:
    return build_model(parse_scenario(scenario_dict(start={"x": 0.5, "y": 1.5, "theta_deg": 0.0}), "unit.toml").world)


def test_pi_settles_within_2_percent_of_step_on_the_floor(floor_model):
    """A 12 rad/s step (0.42 m/s) on the floor: within 2 % after 1 s, both wheels, and stays there."""
    speeds, volts = run_pi(floor_model, [(2.0, 12.0)])
    settled = speeds[500:]
    assert np.abs(settled - 12.0).max() <= 0.02 * 12.0
    assert np.abs(volts).max() <= 12.0


def test_pi_never_commands_beyond_supply_and_recovers_from_saturation():
    """Asking past the no-load speed saturates at 12 V; stepping back down settles without wind-up overshoot."""
    model = lifted_robot()
    speeds, volts = run_pi(model, [(1.0, 60.0), (0.5, 10.0)])
    assert np.abs(volts).max() <= 12.0 + 1e-12
    assert np.isclose(np.abs(volts[:400]).max(), 12.0)
    after_step = speeds[int(1.0 / model.opt.timestep) :]
    settled = after_step[int(0.2 / model.opt.timestep) :]
    assert np.abs(settled - 10.0).max() <= 0.02 * 10.0
    # Wind-up would carry the speed far below the new setpoint before recovering.
    assert after_step.min() >= 10.0 * 0.9
