"""The README and the docs as they are written: their examples run, their links lead somewhere, and every figure
they quote from a run is that run's, to the digits quoted."""

import json
import re
from pathlib import Path

import mujoco
import pytest

import sim
from planner.exact import exact_shortest_path
from sim.loop.planning import problem_for
from sim.loop.summary import result_line
from sim.world.build import build_model
from sim.world.robot import ROBOT_XML, robot_params

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
GOLDEN_TOLERANCES = ROOT / "tests" / "golden" / "tolerances.json"


def text(name: str) -> str:
    return (ROOT / name).read_text()


def python_blocks(*names: str) -> list[str]:
    return [block for name in names for block in re.findall(r"```python\n(.*?)```", text(name), flags=re.S)]


def as_quoted(value: float, quoted: str) -> float:
    """The value rounded to the decimals `quoted` shows."""
    decimals = len(quoted.partition(".")[2])
    return round(value, decimals)


def other_cpus(key: str) -> float:
    """How far another CPU moves the golden `paper` run's figure `key` (tests/golden/tolerances.json holds four times
    the spread scripts/golden_spread.py saw): what a figure quoted from a run may differ by in its last digit."""
    return json.loads(GOLDEN_TOLERANCES.read_text())["runs"]["paper_2"][key] / 4


@pytest.fixture(scope="module")
def paper_run():
    """`make run`'s run, in memory (paper, seed 0), as the README's own lines make it."""
    block = next(block for block in python_blocks("README.md") if "sim.run(" in block)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)
    return namespace["result"]


def test_the_readme_is_a_newcomers_page_and_every_link_leads_somewhere():
    assert len(README.read_text().splitlines()) <= 250
    for page in [README, *DOCS]:
        for target in re.findall(r"\]\(([^)#]+)\)", page.read_text()):
            if "://" not in target:
                assert (page.parent / target).exists(), f"{page.name}: {target}"


def test_the_first_run_is_explained_with_its_own_figures(paper_run):
    """Every figure README's "A first run, explained" quotes, against `paper` seed 0; the printed line to its digits
    where another CPU cannot move them, within what it moves where it can (the sim time, the final heading)."""
    s, section = paper_run.summary, README.read_text().split("## A first run, explained")[1].split("\n## ")[0]
    line = re.search(r"```\n(paper: .*)\n```", section).group(1)
    printed = result_line(s)
    shape = r"paper: goal reached after (\S+) s sim \((\S+)x real time\); final error (\S+) mm, (\S+) deg; cross-track (\S+) mm RMS"
    quoted, measured = re.fullmatch(shape, line).groups(), re.fullmatch(shape, printed).groups()
    sim_time, _, position, heading, cross = quoted
    assert abs(float(sim_time) - s["sim_time_s"]) <= 0.005 + other_cpus("sim_time_s")
    assert float(position) == as_quoted(1e3 * s["final_error"]["position_m"], position) == float(measured[2])
    assert abs(float(heading) - s["final_error"]["heading_deg"]) <= 0.005 + other_cpus("final_error.heading_deg")
    assert float(cross) == as_quoted(1e3 * s["tracking"]["cross_track_rms_m"], cross) == float(measured[4])
    said = {
        "plan_m": re.search(r"safety margin from every obstacle: (\S+) m here", " ".join(section.split())),
        "optimum": re.search(r"(\S+) times the exact optimum's length", section),
        "decoded": re.search(r"decoded in (\S+) % of the frames", section),
        "sim_s": re.search(r"after (\S+) s of sim time", section),
        "final": re.search(r"stopped (\S+) mm and\s+(\S+) deg from the goal", section),
        "cross": re.search(r"its true path (\S+) mm RMS", section),
        "clearance": re.search(r"nearer an obstacle than (\S+) cm", " ".join(section.split())),
        "tilt": re.search(r"tilted more than (\S+) deg", section),
    }
    assert all(said.values()), [k for k, v in said.items() if v is None]
    plan, estimate = s["plan"], s["pose_estimate"]
    scenario = sim.load_scenario("paper")
    optimum = exact_shortest_path(problem_for(scenario, robot_params(build_model(scenario.world)))).length
    checks = {
        "plan_m": plan["length_m"],
        "optimum": paper_run.plan.length / optimum,
        "decoded": 100 * estimate["detected"] / estimate["frames"],
        "sim_s": s["sim_time_s"],
        "cross": 1e3 * s["tracking"]["cross_track_rms_m"],
        "clearance": 1e2 * s["min_clearance_m"],
        "tilt": s["max_tilt_deg"],
    }
    for key, value in checks.items():
        figure = said[key].group(1)
        assert float(figure) == as_quoted(value, figure), (key, figure, value)
    millimetres, degrees = said["final"].groups()
    assert float(millimetres) == as_quoted(1e3 * s["final_error"]["position_m"], millimetres)
    assert float(degrees) == as_quoted(s["final_error"]["heading_deg"], degrees)
    assert s["reached_goal"] and s["final_error"]["tolerance_m"] == 0.01 and s["final_error"]["tolerance_deg"] == 2.0


def test_the_readmes_api_lines_run(paper_run):
    assert paper_run.summary["scenario"] == "paper" and paper_run.summary["seed"] == 0 and paper_run.ok


def test_the_custom_planner_and_controller_example_reaches_the_goal_with_the_figures_quoted(paper_run):
    """docs/api.md's 20-line planner and controller, executed as printed, reach paper's goal, as far off and along
    as long a path as the page says, beside the PSO plan of the same seed."""
    example = next(block for block in python_blocks("docs/api.md") if "class GridPlanner" in block)
    namespace: dict = {}
    exec(compile(example, "docs/api.md", "exec"), namespace)
    summary = namespace["result"].summary
    assert summary["reached_goal"] and not summary["collision"]
    assert summary["plan"]["planner"] == "GridPlanner" and summary["controller"] == "PointAndShoot"
    said = re.search(
        r"reaches the goal \((\S+) mm, (\S+) deg off\) along a grid path of (\S+) m, (\S+) % longer than the PSO plan's"
        r" (\S+) m",
        " ".join(text("docs/api.md").split()),
    )
    assert said is not None
    millimetres, degrees, grid, longer, pso = said.groups()
    grid_m, pso_m = summary["plan"]["length_m"], paper_run.summary["plan"]["length_m"]
    assert float(millimetres) == as_quoted(1e3 * summary["final_error"]["position_m"], millimetres)
    assert float(degrees) == as_quoted(summary["final_error"]["heading_deg"], degrees)
    assert float(grid) == as_quoted(grid_m, grid) and float(pso) == as_quoted(pso_m, pso)
    assert float(longer) == as_quoted(100 * (grid_m / pso_m - 1), longer)


def test_the_api_overview_runs():
    """The API block: load_scenario, run without output, and the stepping object by hand."""
    overview = next(block for block in python_blocks("docs/api.md") if "sim.Simulation(scenario)" in block)
    namespace: dict = {}
    exec(compile(overview, "docs/api.md", "exec"), namespace)
    assert namespace["result"].summary["reached_goal"]
    assert namespace["outcome"].status == "goal reached"


def test_the_gym_pages_speed_limit_is_the_robots():
    """docs/api.md's v_max: the wheels' no-load speed on the tyres, as the environment has it."""
    pytest.importorskip("gymnasium")
    import gymnasium

    import sim.gym  # noqa: F401  (registers the environment)

    said = re.search(r"`env.unwrapped.v_max`, the wheels' no-load speed on the tyres, (\S+) m/s", text("docs/api.md"))
    env = gymnasium.make("diffbot/FollowPath-v0", scenario="paper_ideal")
    try:
        assert float(said.group(1)) == as_quoted(env.unwrapped.v_max, said.group(1))
    finally:
        env.close()


def test_the_table_of_ranges_is_the_configs_own():
    """Every bounded number docs/scenarios.md lists is what the configs enforce, and none is missing."""
    from sim.scenario.parse import range_rows

    page = text("docs/scenarios.md")
    for key, interval, why in range_rows():
        assert f"| `{key}` | {interval} | {why} |" in page, key


def test_the_heights_min_clearance_m_is_explained_by_are_the_robots():
    """docs/outputs.md says what min_clearance_m means under a low obstacle by the robot's own heights: the plate's
    top and underside and the deck's underside, as MuJoCo places them on the floor."""
    model = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    plate, deck = model.geom("plate"), model.geom("deck")
    z = data.geom_xpos[:, 2]
    heights = {
        "the plate's top": z[plate.id] + plate.size[2],
        "under the plate": z[plate.id] - plate.size[2],
        "the deck": z[deck.id] - deck.size[2],
    }
    said = re.search(
        r"robot's height \((\S+) m, the plate's top\).*under the plate \(from (\S+) m\) or the deck "
        r"\(from (\S+) m\)",
        text("docs/outputs.md"),
    )
    assert said is not None
    assert [float(v) for v in said.groups()] == pytest.approx(list(heights.values()), abs=5e-4)
