"""Planner configuration."""

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Placeholder filled in by the planner issue."""

    safety_margin_m: float = 0.03
