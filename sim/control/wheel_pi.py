"""Wheel-speed PI loop: speed setpoints to motor voltages, with back-EMF feedforward and anti-windup."""

from dataclasses import dataclass

from planner.bounds import bounded, check_bounds
from sim.world.motor import MotorParams


@dataclass(frozen=True, kw_only=True)
class WheelControlConfig:
    """PI gains on wheel-speed error: kp in V/(rad/s), ki in V/rad.

    ki = kp / tau puts the PI zero on the lifted wheel's 25 ms mechanical pole. The back-EMF feedforward
    carries the steady voltage, so the integral only trims load torque and model error: it integrates
    only within `integral_band` (rad/s) of the setpoint and is clamped to +-integral_limit (V), so a
    saturated transient cannot wind it up.
    """

    kp: float = bounded(0.6, 0.0, 100.0, "V per rad/s")
    ki: float = bounded(24.0, 0.0, 1e4, "V per rad")
    integral_band: float = bounded(1.0, 0.0, 100.0, "rad/s")
    integral_limit: float = bounded(2.0, 0.0, 24.0, "V")
    feedforward: bool = True

    def __post_init__(self) -> None:
        check_bounds(self)


class WheelSpeedPI:
    """One wheel's PI loop, stepped at the physics rate; the output never leaves the supply range."""

    def __init__(self, config: WheelControlConfig, motor: MotorParams) -> None:
        self.config = config
        self.motor = motor
        self.integral = 0.0  # V
        # Steady-state volts per rad/s with no load: back-EMF plus the viscous loss through R_a.
        self.volts_per_speed = (
            motor.torque_constant**2 + motor.wheel_viscous * motor.resistance
        ) / motor.torque_constant
        # Read once: step() runs at the physics rate.
        self._feedforward = self.volts_per_speed if config.feedforward else 0.0
        self._gains = config.kp, config.ki, config.integral_band, config.integral_limit, motor.supply_voltage

    def step(self, setpoint: float, measured: float, dt: float) -> float:
        """Voltage (V) for one control period of dt seconds."""
        kp, ki, band, bound, limit = self._gains
        error = setpoint - measured
        unclamped = self._feedforward * setpoint + kp * error + self.integral + ki * error * dt
        voltage = min(max(unclamped, -limit), limit)
        # Conditional integration: near the setpoint only, and never while saturated.
        if voltage == unclamped and abs(error) <= band:
            self.integral = min(max(self.integral + ki * error * dt, -bound), bound)
        return voltage
