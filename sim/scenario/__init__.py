"""The scenario wing: a scenario file (TOML, the contract's format) read, overridden by dotted keys, validated
field by field, and held as frozen configurations of every other wing.
"""

from sim.scenario.model import Expectations, Scenario, ScenarioError
from sim.scenario.overrides import parse_set
from sim.scenario.parse import SCENARIOS_DIR, load_scenario, parse_scenario, resolve_path
from sim.scenario.validate import check_clearance, check_world

__all__ = [
    "Expectations",
    "SCENARIOS_DIR",
    "Scenario",
    "ScenarioError",
    "check_clearance",
    "check_world",
    "load_scenario",
    "parse_scenario",
    "parse_set",
    "resolve_path",
]
