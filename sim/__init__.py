"""diffbot's simulation side and its Python API: MuJoCo world, camera, tag decoding, control, the loop, outputs.

    import sim
    scenario = sim.load_scenario("paper")          # a name or a path
    result = sim.run(scenario, seed=0, out=None)   # result.summary is summary.json's dict

Importing the package sets the headless environment's defaults (sim/env.py: EGL, one rasterizer and one OpenCV
thread), before any of its modules imports mujoco, and nothing else: the API's names load on first use.

The wings, each importing only those before it (README, "The house"): camera, world, control and links and
outputs, scenario, loop, experiments; sim/errors.py and sim/env.py are the floor under them all.
"""

from sim import env

env.set_defaults()

# name -> the module that defines it
_API = {
    "load_scenario": "sim.scenario.parse",
    "Scenario": "sim.scenario.model",
    "ScenarioError": "sim.scenario.model",
    "run": "sim.loop",
    "RunResult": "sim.loop",
    "Simulation": "sim.loop",
    "Fleet": "sim.loop",
    "FleetResult": "sim.loop",
    "Outcome": "sim.loop",
    "Planner": "sim.control.plugins",
    "Controller": "sim.control.plugins",
    "FrameSink": "sim.control.plugins",
    "BadInput": "sim.errors",
    "RunFailed": "sim.errors",
}
__all__ = sorted(_API)


def __getattr__(name: str):
    if name in _API:
        import importlib  # a lazy face: the API's modules load only when a name of theirs is asked for

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
