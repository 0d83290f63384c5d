"""The README's examples run as they are written."""

import re
from pathlib import Path

import mujoco
import pytest

from sim.world.robot import ROBOT_XML

README = Path(__file__).resolve().parent.parent / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_the_custom_planner_and_controller_example_reaches_the_goal():
    """The README's 20-line planner and controller, executed as printed, reach paper's goal."""
    example = next(block for block in python_blocks() if "class GridPlanner" in block)
    namespace: dict = {}
    exec(compile(example, "README.md", "exec"), namespace)
    summary = namespace["result"].summary
    assert summary["reached_goal"] and not summary["collision"]
    assert summary["plan"]["length_m"] > 4.0
    assert summary["plan"]["planner"] == "GridPlanner" and summary["controller"] == "PointAndShoot"


def test_the_api_overview_runs():
    """The API block: load_scenario, run without output, and the stepping object by hand."""
    overview = next(block for block in python_blocks() if "sim.Simulation(scenario)" in block)
    namespace: dict = {}
    exec(compile(overview, "README.md", "exec"), namespace)
    assert namespace["result"].summary["reached_goal"]
    assert namespace["outcome"].status == "goal reached"


def test_the_table_of_ranges_is_the_configs_own():
    """Every bounded number the README lists is what the configs enforce, and none is missing."""
    from sim.scenario.parse import range_rows

    text = README.read_text()
    for key, interval, why in range_rows():
        assert f"| `{key}` | {interval} | {why} |" in text, key


def test_the_heights_min_clearance_m_is_explained_by_are_the_robots():
    """The README says what min_clearance_m means under a low obstacle by the robot's own heights: the plate's top and
    underside and the deck's underside, as MuJoCo places them on the floor."""
    model = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    plate, deck = model.geom("plate"), model.geom("deck")
    z = data.geom_xpos[:, 2]
    text = README.read_text()
    heights = {
        "the plate's top": z[plate.id] + plate.size[2],
        "under the plate": z[plate.id] - plate.size[2],
        "the deck": z[deck.id] - deck.size[2],
    }
    said = re.search(
        r"robot's height \((\S+) m, the plate's top\).*under the plate \(from (\S+) m\) or the deck "
        r"\(from (\S+) m\)",
        text,
    )
    assert said is not None
    assert [float(v) for v in said.groups()] == pytest.approx(list(heights.values()), abs=5e-4)
