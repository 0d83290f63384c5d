"""Wheel odometry as a real robot's software gets it: encoder counts, and a wheel radius and half-track that it
believes off from the true ones by a calibration error, so dead reckoning drifts as a real robot's does."""

import math
from dataclasses import dataclass

from planner.bounds import bounded, check_bounds


@dataclass(frozen=True, kw_only=True)
class OdometryConfig:
    """encoder_cpr: counts per wheel revolution (0: exact angles); wheel_radius_error, half_track_error: the
    fractions by which the software's belief differs from the model (0.008: a radius believed 0.8 % large)."""

    encoder_cpr: int = bounded(0, 0, 1_000_000, "counts per wheel turn; 0 reads exact angles")
    wheel_radius_error: float = bounded(0.0, -0.2, 0.2, "a fraction of the true radius")
    half_track_error: float = bounded(0.0, -0.2, 0.2, "a fraction of the true half-track")

    def __post_init__(self) -> None:
        check_bounds(self)


class Encoders:
    """Reads (left, right) wheel angles as counts would give them, and the geometry the software believes."""

    def __init__(self, config: OdometryConfig, wheel_radius: float, half_track: float) -> None:
        self.step = 2 * math.pi / config.encoder_cpr if config.encoder_cpr else 0.0
        self.wheel_radius = wheel_radius * (1.0 + config.wheel_radius_error)
        self.half_track = half_track * (1.0 + config.half_track_error)

    def read(self, angles: tuple[float, float]) -> tuple[float, float]:
        """The angles (rad) quantised to whole counts, as an encoder's counter reports them."""
        if not self.step:
            return angles
        return tuple(math.floor(a / self.step) * self.step for a in angles)
