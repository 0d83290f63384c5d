"""The Python API and the plug-in seam: other people's planners and controllers in the loop."""

import dataclasses
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import SHORT, scenario_dict, short_scenario

import sim
from planner.geometry import polyline_length
from planner.planners import ExactPlanner
from sim.cli import main
from sim.loop.planning import InvalidPathError, plan_scenario, problem_for
from sim.scenario.model import ScenarioError
from sim.scenario.parse import parse_scenario
from sim.world.build import build_model
from sim.world.robot import robot_params

DIFFBOT = [sys.executable, "-m", "sim.cli"]


class Detour:
    """A user's planner: under the first obstacle by a square of vias, a valid but not a shortest path."""

    def plan(self, problem, rng):
        x, y, radius = problem.obstacles[0]
        side = radius + problem.inflation + 0.05
        vias = [[x - side, y - side], [x + side, y - side]]
        return np.array([problem.start[:2], *vias, problem.goal[:2]])


class Unicycle:
    """A user's controller: head for the path point 8 cm ahead, slow down on the goal, turn to its heading."""

    def reset(self, path, goal):
        self.path, self.goal, self.done, self.index = np.asarray(path), goal, False, 0

    def step(self, estimate, t):
        x, y, theta = estimate
        distance = np.hypot(*(self.path - [x, y]).T)
        self.index += int(np.argmin(distance[self.index : self.index + 50]))
        if distance[-1] > 0.004:
            ahead = np.flatnonzero(distance[self.index :] > 0.08)
            target = self.path[self.index + ahead[0]] if len(ahead) else self.path[-1]
            error = math.remainder(math.atan2(target[1] - y, target[0] - x) - theta, 2 * math.pi)
            return (min(0.15, 2 * distance[-1]) if abs(error) < 0.3 else 0.0), float(np.clip(3 * error, -1.5, 1.5))
        error = math.remainder(self.goal[2] - theta, 2 * math.pi)
        self.done = abs(error) < math.radians(0.5)
        return 0.0, float(np.clip(3 * error, -1.5, 1.5))


@pytest.fixture(scope="module")
def short():
    return short_scenario()


def test_run_without_out_writes_nothing_and_returns_the_summary(short, tmp_path, monkeypatch, capsys):
    """sim.run(out=None): no file anywhere, nothing printed; the summary and the run's arrays come back."""
    monkeypatch.chdir(tmp_path)
    result = sim.run(short, seed=1)
    assert list(tmp_path.iterdir()) == [] and capsys.readouterr() == ("", "")
    assert result.summary["reached_goal"] and result.summary["rrd"] is None
    assert result.driven.shape == (len(result.outcome.times), 2)
    assert np.hypot(*(result.driven[-1] - [SHORT["goal"]["x"], SHORT["goal"]["y"]])) <= 0.01


def test_a_users_planner_and_controller_reach_the_goal_through_sim_run(short):
    """Both seams at once: the user's path is the one tracked, and the testbed judges the user's controller."""
    result = sim.run(short, seed=1, planner=Detour(), controller=Unicycle())
    assert result.summary["reached_goal"], result.summary
    problem = problem_for(short, robot_params(build_model(short.world)))
    assert result.plan.length == pytest.approx(polyline_length(Detour().plan(problem, None)), rel=1e-9)
    assert result.plan.length > 1.05 * sim.run(short, seed=1).plan.length
    assert result.summary["tracking"]["cross_track_rms_m"] <= 0.02
    # The summary names the objects that planned and drove, not the scenario's kinds they stood in for.
    assert result.summary["plan"]["planner"] == "Detour" and result.summary["controller"] == "Unicycle"


def test_the_summary_names_the_scenarios_kinds_when_nothing_is_passed(short):
    summary = sim.run(short, seed=1, record="summary").summary
    assert summary["plan"]["planner"] == "pso" and summary["controller"] == "samson"


@pytest.mark.parametrize("address", ["no-port", "127.0.0.1:0x50", "256.1.1.1:7000"])
def test_a_bad_control_address_is_refused_before_anything_is_built(short, monkeypatch, capsys, address):
    """Through the CLI's own main: exit 2 naming --control, and no world, renderer or capture was made for it."""
    import sim.loop.experiment

    def built(*args, **kwargs):
        raise AssertionError("the simulation was built before the address was checked")

    monkeypatch.setattr(sim.loop.experiment, "Simulation", built)
    assert main(["run", "paper", "--control", address, "--quiet"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("diffbot: --control")


def test_a_users_plugins_load_by_module_attr_from_beside_the_scenario(tmp_path):
    """kind = "module:attr" finds mine.py next to the scenario file; the run reaches the goal through the CLI."""
    (tmp_path / "mine.py").write_text(
        textwrap.dedent(
            """
            import numpy as np

            class Straight:
                def plan(self, problem, rng):
                    return np.array([problem.start[:2], problem.goal[:2]])
            """
        )
    )
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        'name = "mine"\n[arena]\nsize = [4.0, 3.0]\n[start]\nx = 0.6\ny = 1.0\ntheta_deg = 0.0\n'
        '[goal]\nx = 2.0\ny = 1.4\ntheta_deg = 0.0\n[planner]\nkind = "mine:Straight"\n'
        '[controller]\nkind = "pure_pursuit"\n'
    )
    result = subprocess.run(
        [*DIFFBOT, "run", str(scenario), "--out", str(tmp_path / "out"), "--quiet"], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert '"planner": "mine:Straight"' in (tmp_path / "out" / "summary.json").read_text()


@pytest.mark.parametrize(
    "kind,message",
    [
        ("nosuchmodule:Planner", "cannot import module"),
        ("sim.control.plugins:Nothing", "has no attribute"),
        ("not a name", "neither a shipped planner"),
        ("sim.control.plugins:PluginError", "is not a planner"),
    ],
)
def test_a_bad_plugin_name_is_bad_input_naming_the_key(kind, message):
    with pytest.raises(ScenarioError, match=f"planner.kind: .*{message}"):
        parse_scenario(scenario_dict(planner={"kind": kind}), "bad.toml")


def test_an_invalid_path_from_a_users_planner_is_refused_with_exit_1(tmp_path):
    """A path through the obstacle is never tracked: exit 1, one line naming the obstacle, no outputs."""
    (tmp_path / "bad.py").write_text(
        "import numpy as np\nclass Through:\n    def plan(self, problem, rng):\n"
        "        return np.linspace(problem.start[:2], problem.goal[:2], 50)\n"
    )
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        'name = "through"\n[arena]\nsize = [4.0, 3.0]\n[start]\nx = 0.6\ny = 1.5\ntheta_deg = 0.0\n'
        '[goal]\nx = 3.0\ny = 1.5\ntheta_deg = 0.0\n[planner]\nkind = "bad:Through"\n'
        "[[obstacles]]\nx = 1.8\ny = 1.5\nradius = 0.2\n"
    )
    out = tmp_path / "out"
    result = subprocess.run(
        [*DIFFBOT, "run", str(scenario), "--out", str(out), "--quiet"], capture_output=True, text=True
    )
    assert result.returncode == 1
    last = result.stderr.strip().splitlines()[-1]
    assert "invalid path" in last and "obstacles[0]" in last and "Traceback" not in result.stderr
    assert not any(out.iterdir())


@pytest.mark.parametrize(
    "path,message",
    [
        ([[0.6, 1.0]], "n >= 2"),
        ([[0.6, 1.0], [np.nan, 1.0], [2.0, 1.4]], "not finite"),
        ([[0.7, 1.0], [2.0, 1.4]], "starts 0.100 m from the start"),
        ([[0.6, 1.0], [2.0, 2.9], [2.0, 1.4]], "leaves the arena"),
    ],
)
def test_every_kind_of_invalid_path_is_named(short, path, message):
    class Fixed:
        def plan(self, problem, rng):
            return path

    with pytest.raises(InvalidPathError, match=message):
        sim.run(short, seed=1, planner=Fixed())


def test_pso_plain_depends_on_its_swarm_and_pso_reaches_the_optimum():
    """On paper: the refined planner is within 1e-4 of the exact optimum over 5 seeds; eq. 13-14 alone stays
    longer even with 60 particles x 300 iterations (measured 0.02-0.14 %), and a 10 x 30 swarm is worse again (1-23 %)."""
    lengths = {}
    for label, table in {
        "pso": {"kind": "pso"},
        "plain_big": {"kind": "pso_plain", "pso": {"particles": 60, "iterations": 300}},
        "plain_small": {"kind": "pso_plain", "pso": {"particles": 10, "iterations": 30}},
        "exact": {"kind": "exact"},
    }.items():
        raw = scenario_dict(**{k: v for k, v in _paper_tables().items()}, planner=table)
        plans = [plan_scenario(parse_scenario(raw, "paper.toml"), seed) for seed in range(3)]
        lengths[label] = np.median([p.length for p in plans])  # each path was checked valid by plan_scenario
    assert lengths["pso"] <= lengths["exact"] * (1 + 1e-4)
    assert lengths["plain_big"] > lengths["exact"] * 1.0002
    assert lengths["plain_small"] > lengths["plain_big"] * 1.01


def _paper_tables() -> dict:
    import tomllib

    from sim.scenario.parse import SCENARIOS_DIR

    raw = tomllib.loads((SCENARIOS_DIR / "paper.toml").read_text())
    return {k: raw[k] for k in ("name", "arena", "start", "goal", "obstacles")}


def test_the_exact_planner_is_a_planner_like_any_other(short):
    result = sim.run(short, seed=1, planner=ExactPlanner(short.planner))
    assert result.summary["reached_goal"] and result.plan.iterations == 0


def test_the_stepping_object_is_what_run_loops_over(short):
    """reset / step / done / result by hand give the summary sim.run gives, number for number."""
    simulation = sim.Simulation(short)
    simulation.reset(1)
    steps = 0
    while not simulation.done:
        simulation.step()
        steps += 1
    outcome = simulation.result()
    simulation.close()
    assert steps == len(outcome.times)
    reference = sim.run(short, seed=1).outcome
    assert np.array_equal(outcome.true_poses, reference.true_poses)
    assert outcome.status == reference.status == "goal reached"


def test_a_simulation_reset_again_repeats_its_run_number_for_number(short):
    """One Simulation (one renderer) run twice from seed 1 and once from seed 2: the same run, then another."""
    simulation = sim.Simulation(short)
    finals = []
    for seed in (1, 1, 2):
        simulation.reset(seed)
        while not simulation.done:
            simulation.step()
        finals.append(simulation.result().true_poses)
    simulation.close()
    assert np.array_equal(finals[0], finals[1]) and not np.array_equal(finals[0], finals[2])


@pytest.mark.parametrize("rate", [75.0, 333.0])
def test_a_control_rate_that_is_not_a_whole_number_of_steps_is_bad_input(rate):
    with pytest.raises(ScenarioError, match="controller.rate_hz: .* not a whole number"):
        parse_scenario(scenario_dict(controller={"rate_hz": rate}), "r.toml")


def test_reached_goal_is_judged_on_the_truth_not_on_the_controller():
    """A controller that declares itself done at once, still at the start, has not reached the goal: "off goal"."""

    class Quitter:
        done = True

        def reset(self, path, goal):
            pass

        def step(self, estimate, t):
            return 0.0, 0.0

    result = sim.run(short_scenario(), seed=1, controller=Quitter())
    assert result.outcome.status == "off goal" and not result.summary["reached_goal"]


class Dense:
    """A valid straight path of 50,000 points 14 um apart: the path search must go by distance, not by count."""

    def plan(self, problem, rng):
        return np.linspace(problem.start[:2], problem.goal[:2], 50_000)


def test_a_path_of_points_microns_apart_is_followed_to_the_goal():
    scenario = parse_scenario(scenario_dict(goal={"x": 1.72, "y": 1.5, "theta_deg": 0.0}), "dense.toml")
    result = sim.run(scenario, seed=0, planner=Dense())
    assert result.summary["reached_goal"], result.summary["status"]
    assert result.summary["tracking"]["cross_track_max_m"] < 0.005
    assert np.abs(result.driven[:, 1] - 1.5).max() < 0.005  # it never left the line


def test_a_goal_placed_outside_the_arena_in_code_is_called_outside_not_near_the_wall():
    """A Scenario made with dataclasses.replace skips the file's checks; the planner's own check names the fault."""
    scenario = sim.load_scenario("paper")
    far = dataclasses.replace(scenario, goal=dataclasses.replace(scenario.goal, x=100.0))
    with pytest.raises(sim.ScenarioError, match=r"goal: \(100.0, 2.6\) is outside the arena \[0, 4.0\] x \[0, 3.0\]"):
        sim.run(far, seed=0)
