"""The paper's DC motor model (eq. 11, and eq. 12 with L_a = 0) at the wheel, as a reference for MuJoCo's <dcmotor>."""

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True, kw_only=True)
class MotorParams:
    """One gearmotor seen from its wheel: the constants of eq. 11 with the gear folded in."""

    resistance: float  # R_a (ohm)
    inductance: float  # L_a (H); 0 for the reduced model of eq. 12
    motor_constant: float  # K = K_t = K_w at the motor shaft (N m/A = V s/rad)
    rotor_inertia: float  # at the motor shaft (kg m^2)
    viscous: float  # nu at the motor shaft (N m s/rad)
    gear: float  # motor turns per wheel turn
    supply_voltage: float  # (V)

    @property
    def torque_constant(self) -> float:
        """K_t at the wheel (N m/A)."""
        return self.motor_constant * self.gear

    @property
    def wheel_viscous(self) -> float:
        """nu at the wheel (N m s/rad): MuJoCo reflects actuator damping through gear^2."""
        return self.viscous * self.gear**2

    def no_load_speed(self, voltage: float) -> float:
        """Wheel speed at which back-EMF and friction balance `voltage` with no load (rad/s)."""
        kt = self.torque_constant
        return kt * voltage / (kt**2 + self.wheel_viscous * self.resistance)


def motor_params(model: mujoco.MjModel, actuator: int) -> MotorParams:
    """Read one <dcmotor>'s constants from the compiled model."""
    gain = model.actuator_gainprm[actuator]
    time_constant = model.actuator_dynprm[actuator][0]
    return MotorParams(
        resistance=float(gain[0]),
        inductance=float(time_constant * gain[0]),
        motor_constant=float(gain[1]),
        rotor_inertia=float(model.actuator_armature[actuator]),
        viscous=float(model.actuator_damping[actuator]),
        gear=float(model.actuator_gear[actuator, 0]),
        supply_voltage=float(model.actuator_ctrlrange[actuator, 1]),
    )


def eq11_derivatives(
    motor: MotorParams, inertia: float, current: float, speed: float, voltage: float, load: float
) -> tuple[float, float]:
    """Eq. 11 at the wheel: (di/dt, d(phi_dot)/dt) for a wheel of total spin `inertia` (kg m^2)."""
    di = (voltage - motor.resistance * current - motor.torque_constant * speed) / motor.inductance
    dw = (motor.torque_constant * current - motor.wheel_viscous * speed - load) / inertia
    return di, dw


def eq11_step_response(
    motor: MotorParams, inertia: float, voltage: float, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Current (A) and wheel speed (rad/s) after a voltage step from rest, eq. 11 with no load, solved exactly.

    Eq. 11 is linear, x' = A x + b E, so x(t) = A^-1 (e^{A t} - 1) b E; solved by eigen-decomposition.
    """
    kt, ra, la = motor.torque_constant, motor.resistance, motor.inductance
    a = np.array([[-ra / la, -kt / la], [kt / inertia, -motor.wheel_viscous / inertia]])
    b = np.array([voltage / la, 0.0])
    eigvals, eigvecs = np.linalg.eig(a)
    coeffs = np.linalg.solve(eigvecs, np.linalg.solve(a, b))
    states = np.real((eigvecs[None] * ((np.exp(np.outer(times, eigvals)) - 1.0) * coeffs)[:, None, :]).sum(axis=2))
    return states[:, 0], states[:, 1]


def eq12_time_constant(motor: MotorParams, inertia: float) -> float:
    """Mechanical time constant of eq. 12: I_s / (K_w K_t / R_a + nu) (s)."""
    return inertia / (motor.torque_constant**2 / motor.resistance + motor.wheel_viscous)


def eq12_step_response(motor: MotorParams, inertia: float, voltage: float, times: np.ndarray) -> np.ndarray:
    """Wheel speed (rad/s) after a voltage step from rest, eq. 12 (L_a = 0) with no load, closed form."""
    return motor.no_load_speed(voltage) * (1.0 - np.exp(-times / eq12_time_constant(motor, inertia)))
