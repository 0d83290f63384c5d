"""The loop wing: one run from a scenario and a seed. The planner's problem and the check of its path, the closed
loop as a stepping object (Simulation), the camera's capture (inline or in a process of its own), what the decoder
believes of the camera, the run's outcome and summary, and `run`, the experiment that ties them to the outputs.

Its face is lazy: the capture's process imports sim.loop.transport alone, without the recording's SDK.
"""

_API = {
    "run": "sim.loop.experiment",
    "RunResult": "sim.loop.results",
    "Simulation": "sim.loop.simulation",
    "Fleet": "sim.loop.fleet",
    "FleetOutcome": "sim.loop.outcome",
    "FleetResult": "sim.loop.results",
    "Outcome": "sim.loop.outcome",
    "Timing": "sim.loop.outcome",
    "summarise": "sim.loop.summary",
    "plan_scenario": "sim.loop.planning",
    "problem_for": "sim.loop.planning",
    "InvalidPathError": "sim.loop.planning",
}
__all__ = sorted(_API)


def __getattr__(name: str):
    if name in _API:
        import importlib  # lazy, as the package's own face

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'sim.loop' has no attribute {name!r}")
