"""OMPL as a planner (`[planner] kind = "ompl"`, the `ompl` extra): through the CLI, checked as every planner is."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.exact import exact_shortest_path
from planner.ompl_planner import SOLVE_SHARE, simplified
from planner.refine import is_valid
from sim.loop.planning import plan_scenario, problem_for, scenario_robot
from sim.scenario.parse import load_scenario

DIFFBOT = [sys.executable, "-m", "sim.cli"]
CLUTTERED = Path(__file__).resolve().parent.parent / "models" / "scenarios" / "cluttered.toml"


def ompl_scenario(tmp_path: Path, table: str) -> Path:
    """The shipped `cluttered` scenario planned by OMPL with the given [planner.ompl] lines."""
    path = tmp_path / "ompl.toml"
    path.write_text(CLUTTERED.read_text() + f'\n[planner]\nkind = "ompl"\n\n[planner.ompl]\n{table}\n')
    return path


def diffbot(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*DIFFBOT, *args], cwd=cwd, capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.parametrize("algorithm", ["BITstar", "RRTConnect"])
def test_an_ompl_plan_keeps_the_clearance_and_is_no_shorter_than_the_optimum(tmp_path, algorithm):
    """`diffbot plan` with OMPL: exit 0, nothing on stderr (no binding noise at exit), a path from start to goal
    whose points are at most 2 cm apart, valid against the clearance (OMPL's motions are checked as whole
    segments), at least the exact optimum long."""
    path = ompl_scenario(tmp_path, f'algorithm = "{algorithm}"\ntime_budget_s = 0.2')
    done = diffbot("plan", str(path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    plan = json.loads(done.stdout)
    points = np.array(plan["path"])
    scenario = load_scenario(str(path))
    problem = problem_for(scenario, scenario_robot(scenario))
    assert points[0] == pytest.approx(problem.start_xy, abs=1e-6)
    assert points[-1] == pytest.approx(problem.goal_xy, abs=1e-6)
    assert np.hypot(*np.diff(points, axis=0).T).max() <= 0.02 + 1e-6
    # The JSON rounds to the micrometre; the path itself, as the loop would track it, is checked exactly.
    tracked = plan_scenario(scenario, 0, scenario_robot(scenario))
    assert is_valid(problem, tracked.path)
    assert tracked.length >= exact_shortest_path(problem).length - 1e-9
    # An optimising planner solves for SOLVE_SHARE of its budget (the simplifier may end before the rest); RRTConnect
    # returns its first path.
    assert plan["plan_time_s"] < 5.0
    assert plan["plan_time_s"] >= SOLVE_SHARE * 0.2 - 0.005 or algorithm == "RRTConnect"


def test_an_unknown_ompl_algorithm_or_budget_is_bad_input_naming_the_key(tmp_path):
    for table, key in (('algorithm = "RRTsharp"', "planner.ompl.algorithm"), ("time_budget_s = 0", "time_budget_s")):
        done = diffbot("plan", str(ompl_scenario(tmp_path, table)), cwd=tmp_path)
        assert done.returncode == 2
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and key in lines[0] and "Traceback" not in done.stderr


def test_ompl_missing_is_one_line_saying_how_to_install_it(tmp_path):
    """With OMPL not importable (a stand-in package that raises ImportError shadows it), a scenario that asks for
    it is bad input: exit 2, one line naming planner.kind and the pip command, no output folder."""
    shadow = tmp_path / "shadow" / "ompl"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('No module named ompl (shadowed by the test)')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shadow.parent), *sys.path])}
    path = ompl_scenario(tmp_path, 'algorithm = "BITstar"')
    for command in (["plan", str(path)], ["run", str(path), "--out", str(tmp_path / "out")]):
        done = diffbot(*command, cwd=tmp_path, env=env)
        assert done.returncode == 2
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "planner.kind" in lines[0] and "pip install -e '.[ompl]'" in lines[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("algorithm", ["SORRTstar", "AORRTC", "BITstar"])
def test_a_free_straight_line_is_the_plan_whatever_the_algorithm(tmp_path, algorithm):
    """On `open` the straight segment is the optimum: it comes back at once, start first (SORRTstar planned forever
    there, deaf to SIGTERM, and AORRTC returned two goal states)."""
    path = tmp_path / "open.toml"
    shipped = Path(__file__).resolve().parent.parent / "models" / "scenarios" / "open.toml"
    path.write_text(
        shipped.read_text() + f'\n[planner]\nkind = "ompl"\n\n[planner.ompl]\nalgorithm = "{algorithm}"\n'
        "time_budget_s = 0.2\n"
    )
    done = diffbot("plan", str(path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    points = np.array(json.loads(done.stdout)["path"])
    assert points[0] == pytest.approx([0.5, 0.5], abs=1e-6) and points[-1] == pytest.approx([3.5, 2.5], abs=1e-6)
    assert np.hypot(*np.diff(points, axis=0).T).sum() == pytest.approx(np.hypot(3.0, 2.0), abs=1e-6)


def test_ompl_paths_go_through_omplsimplifier():
    """A path that zigzags along the PSO plan of `cluttered` (every other point pushed 5 cm aside where that stays
    clear) comes back from OMPL's simplifier within 1 % of the exact optimum, still keeping the clearance."""
    scenario = load_scenario(str(CLUTTERED))
    robot = scenario_robot(scenario)
    problem = problem_for(scenario, robot)
    optimum = exact_shortest_path(problem).length
    points = plan_scenario(scenario, 0, robot).path[::5]
    points = np.vstack([points, plan_scenario(scenario, 0, robot).path[-1]])
    wander = points.copy()
    for k in range(1, len(points) - 1, 2):
        a, b = points[k - 1], points[k + 1]
        side = np.array([-(b - a)[1], (b - a)[0]]) / max(np.hypot(*(b - a)), 1e-9)
        moved = points[k] + 0.05 * side
        if is_valid(problem, np.array([wander[k - 1], moved, b])):
            wander[k] = moved
    assert np.hypot(*np.diff(wander, axis=0).T).sum() > 1.01 * optimum
    result = simplified(problem, wander, 0.1)
    assert is_valid(problem, result)
    assert np.hypot(*np.diff(result, axis=0).T).sum() < 1.01 * optimum


def test_an_ompl_table_under_another_planner_is_bad_input(tmp_path):
    """[planner.ompl] with kind left at "pso" configures nothing: exit 2 naming planner.ompl, not silently ignored."""
    path = tmp_path / "ignored.toml"
    path.write_text(CLUTTERED.read_text() + '\n[planner.ompl]\nalgorithm = "BITstar"\n')
    done = diffbot("plan", str(path), cwd=tmp_path)
    assert done.returncode == 2 and 'planner.ompl: configures kind = "ompl" alone' in done.stderr
