"""Every shipped scenario, end to end and headless, meets the closed-loop figures."""

import pytest

from sim.experiment import run
from sim.scenario import SCENARIOS_DIR, load_scenario

SHIPPED = sorted(path.stem for path in SCENARIOS_DIR.glob("*.toml"))
REQUIRED = {"paper", "cluttered", "narrow_gap", "behind_wall", "reverse_heading", "near_boundary", "open"}


def test_the_contract_scenarios_are_shipped():
    assert REQUIRED <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_reaches_its_goal_pose(name, tmp_path):
    """Goal within 1 cm and 2 deg, no contact with any obstacle, cross-track <= 1 cm RMS."""
    summary = run(load_scenario(name), seed=0, out=tmp_path).summary
    assert summary["reached_goal"], summary
    assert not summary["collision"]
    assert summary["final_error"]["position_m"] <= 0.01
    assert summary["final_error"]["heading_deg"] <= 2.0
    assert summary["tracking"]["cross_track_rms_m"] <= 0.01
    assert summary["pose_estimate"]["detected"] >= 0.95 * summary["pose_estimate"]["frames"]


@pytest.mark.slow
@pytest.mark.parametrize("index", range(0, 18, 3))
def test_random_scenario_reaches_its_goal_pose(index, tmp_path):
    """The planner benchmark's random scenarios (4-16 obstacles), end to end: the same figures. `pytest -m slow`."""
    from sim.planning import default_robot
    from sim.random_scenarios import benchmark_scenarios

    scenario = benchmark_scenarios(default_robot())[index]
    summary = run(scenario, seed=0, out=tmp_path).summary
    assert summary["reached_goal"] and not summary["collision"]
    assert summary["final_error"]["position_m"] <= 0.01
    assert summary["final_error"]["heading_deg"] <= 2.0
    assert summary["tracking"]["cross_track_rms_m"] <= 0.01
