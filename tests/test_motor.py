"""MuJoCo's <dcmotor> against the paper's motor model (eq. 11, 12) on a lifted wheel."""

import mujoco
import numpy as np
import pytest
from conftest import lifted_robot

from sim.world.motor import eq11_derivatives, eq11_step_response, eq12_step_response, eq12_time_constant, motor_params
from sim.world.robot import ROBOT_XML, robot_params

VOLTAGE = 12.0


def spin_up(model: mujoco.MjModel, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step both motors to VOLTAGE from rest; (times, left wheel speed, left current) sampled every step."""
    data = mujoco.MjData(model)
    steps = int(round(seconds / model.opt.timestep))
    speed, current = np.zeros(steps + 1), np.zeros(steps + 1)
    data.ctrl[:] = VOLTAGE
    for k in range(steps):
        mujoco.mj_step(model, data)
        speed[k + 1] = data.qvel[0]
        current[k + 1] = data.act[0] if model.na else np.nan
    return np.arange(steps + 1) * model.opt.timestep, speed, current


@pytest.fixture(scope="module")
def wheel_inertia() -> float:
    return robot_params(mujoco.MjModel.from_xml_path(str(ROBOT_XML))).wheel_inertia


def test_eq12_step_matches_closed_form_time_constant_and_speed(wheel_inertia):
    """Without inductance, the voltage step reaches eq. 12's speed with its time constant, within 1 %."""
    model = lifted_robot(inductance=False)
    motor = motor_params(model, 0)
    times, speed, _ = spin_up(model, 0.4)
    reference = eq12_step_response(motor, wheel_inertia, VOLTAGE, times)
    assert speed[-1] == pytest.approx(reference[-1], rel=0.01)
    measured_tau = np.interp((1 - np.exp(-1)) * speed[-1], speed, times)
    assert measured_tau == pytest.approx(eq12_time_constant(motor, wheel_inertia), rel=0.01)
    assert np.abs(speed - reference).max() <= 0.01 * reference[-1]


def test_eq11_step_matches_exact_solution_with_inductance(wheel_inertia):
    """With L_a, speed and armature current follow eq. 11's solution within 1 % once the step resolves L_a/R_a."""
    model = lifted_robot(timestep=2e-5)
    motor = motor_params(model, 0)
    assert motor.inductance == pytest.approx(0.002)
    times, speed, current = spin_up(model, 0.3)
    ref_current, ref_speed = eq11_step_response(motor, wheel_inertia, VOLTAGE, times)
    assert np.abs(speed - ref_speed).max() <= 0.01 * ref_speed[-1]
    assert np.abs(current - ref_current).max() <= 0.01 * ref_current.max()


def test_eq11_default_step_keeps_time_constant_and_speed(wheel_inertia):
    """At the default 2 ms step (coarser than L_a/R_a = 0.9 ms) rise time and final speed stay within 1 % of eq. 11."""
    model = lifted_robot()
    motor = motor_params(model, 0)
    times, speed, _ = spin_up(model, 0.3)
    _, ref_speed = eq11_step_response(motor, wheel_inertia, VOLTAGE, times)
    rise = (1 - np.exp(-1)) * ref_speed[-1]
    assert np.interp(rise, speed, times) == pytest.approx(np.interp(rise, ref_speed, times), rel=0.01)
    assert speed[-1] == pytest.approx(ref_speed[-1], rel=0.01)


def test_motor_constants_read_back_from_model():
    """The compiled <dcmotor> carries the datasheet-derived constants of models/robot.xml."""
    motor = motor_params(mujoco.MjModel.from_xml_path(str(ROBOT_XML)), 0)
    assert motor.resistance == pytest.approx(12 / 5.5, rel=1e-3)
    assert motor.motor_constant == pytest.approx(12 / (10000 * 2 * np.pi / 60), rel=1e-3)
    assert motor.gear == 30 and motor.supply_voltage == 12
    # No-load wheel speed at 12 V is the datasheet's 10000 rpm / 30, less the viscous loss.
    assert motor.no_load_speed(12.0) == pytest.approx(10000 / 30 * 2 * np.pi / 60, rel=0.05)


def test_eq11_closed_form_is_a_solution_of_the_ode(wheel_inertia):
    """Integrating eq. 11 numerically (RK4, 10 us) from rest lands on the exact solution used above."""
    motor = motor_params(mujoco.MjModel.from_xml_path(str(ROBOT_XML)), 0)
    dt, steps = 1e-5, 20000
    state = np.zeros(2)
    for _ in range(steps):

        def f(s):
            return np.array(eq11_derivatives(motor, wheel_inertia, s[0], s[1], VOLTAGE, 0.0))

        k1 = f(state)
        k2 = f(state + 0.5 * dt * k1)
        k3 = f(state + 0.5 * dt * k2)
        k4 = f(state + dt * k3)
        state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    current, speed = eq11_step_response(motor, wheel_inertia, VOLTAGE, np.array([steps * dt]))
    assert state == pytest.approx([current[0], speed[0]], rel=1e-6)
