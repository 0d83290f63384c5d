"""Path-tracking controller."""

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    cruise_speed: float = 0.3
