"""The experiments wing: many runs and their figures. Suites (scenario files against their [expect] tables),
sweeps (scenario x seed x values, locally or on Ray), each run in a process of its own, the benchmarks, and
the random scenarios they draw.
"""

from sim.experiments.bench import run_benchmarks
from sim.experiments.random_scenarios import (
    benchmark_scenarios,
    dense_scenarios,
    growth_scenarios,
    hall_scenarios,
    random_scenario,
)
from sim.experiments.runner import RunRecord, RunSpec, run_one
from sim.experiments.suite import run_suite, seed_range
from sim.experiments.sweep import execute, plan_sweep

__all__ = [
    "RunRecord",
    "RunSpec",
    "benchmark_scenarios",
    "dense_scenarios",
    "execute",
    "growth_scenarios",
    "hall_scenarios",
    "plan_sweep",
    "random_scenario",
    "run_benchmarks",
    "run_one",
    "run_suite",
    "seed_range",
]
