"""What a run gives its caller: one robot's RunResult, or a fleet's FleetResult (sim.run's return)."""

from dataclasses import dataclass

import numpy as np

from planner.pso_planner import Plan
from sim.loop.outcome import FleetOutcome, Outcome


@dataclass(frozen=True)
class RunResult:
    """One run: `summary` is summary.json's dict; the plan and the outcome's arrays are the run's measurements."""

    summary: dict
    plan: Plan
    outcome: Outcome

    @property
    def ok(self) -> bool:
        return self.outcome.reached_goal

    @property
    def driven(self) -> np.ndarray:
        """(n, 2) true axle-centre positions at each control step (m)."""
        return self.outcome.driven

    @property
    def estimates(self) -> np.ndarray:
        """(n, 3) the estimate the controller was given at each control step (NaN before the first decode)."""
        return self.outcome.estimates


@dataclass(frozen=True)
class FleetResult:
    """A fleet's run ([[robots]]): `summary` is summary.json's dict; `robots` each robot's own RunResult (its
    summary as summary.json's `robots` has it, its plan, its outcome) by name; `outcome` the fleet's."""

    summary: dict
    robots: dict[str, RunResult]
    outcome: FleetOutcome

    @property
    def ok(self) -> bool:
        return self.outcome.reached_goal
