"""Scenario files: every bad-input rule names its field; a scenario's obstacles land in the compiled model."""

import math

import cv2
import mujoco
import numpy as np
import pytest
from conftest import scenario_dict

from sim.camera.tag import TagConfig, tag_image
from sim.scenario.model import ScenarioError
from sim.scenario.parse import load_scenario, parse_scenario
from sim.scenario.validate import check_clearance
from sim.world.build import build_model, obstacle_geoms
from sim.world.robot import ROBOT_XML, SCENE_XML, TAG_TEXTURE, robot_params

OBSTACLES = [{"x": 1.3, "y": 1.1, "radius": 0.25}, {"x": 2.5, "y": 2.0, "radius": 0.1}]

BAD = [
    ("missing_goal", {"goal": None}, "goal"),
    ("unknown_top_key", {"obstacle": [{"x": 1.0, "y": 1.0, "radius": 0.1}]}, "obstacle"),
    ("angle_as_string", {"start": {"x": 1.0, "y": 1.0, "theta_deg": "90"}}, "start.theta_deg"),
    ("nan_x", {"goal": {"x": math.nan, "y": 1.0, "theta_deg": 0.0}}, "goal.x"),
    ("zero_arena", {"arena": {"size": [0.0, 3.0]}}, "arena.size[0]"),
    ("negative_arena", {"arena": {"size": [4.0, -3.0]}}, "arena.size[1]"),
    ("arena_three_values", {"arena": {"size": [4.0, 3.0, 1.0]}}, "arena.size"),
    ("zero_radius", {"obstacles": [{"x": 2.0, "y": 1.0, "radius": 0.0}]}, "obstacles[0].radius"),
    ("negative_radius", {"obstacles": [{"x": 2.0, "y": 1.0, "radius": -0.2}]}, "obstacles[0].radius"),
    ("obstacle_typo", {"obstacles": [{"x": 2.0, "y": 1.0, "raduis": 0.2}]}, "obstacles[0].raduis"),
    ("start_outside", {"start": {"x": 5.0, "y": 1.0, "theta_deg": 0.0}}, "start"),
    ("unknown_option", {"camera": {"widht": 640}}, "camera.widht"),
    ("wrong_choice", {"motors": {"model": "eq13"}}, "motors.model"),
    ("bool_for_number", {"camera": {"fps": True}}, "camera.fps"),
    ("empty_name", {"name": ""}, "name"),
    ("pso_out_of_range", {"planner": {"pso": {"inertia": 1.5}}}, "planner.pso.inertia"),
    ("pso_not_a_table", {"planner": {"pso": 3}}, "planner.pso"),
    ("timestep_too_long", {"sim": {"timestep": 0.01}}, "sim.timestep"),
]


@pytest.mark.parametrize("tables,field", [(t, f) for _, t, f in BAD], ids=[name for name, _, _ in BAD])
def test_bad_input_raises_naming_its_field(tables, field):
    """Each contract rule raises ScenarioError whose message names the file and the field."""
    raw = scenario_dict(**{k: v for k, v in tables.items() if v is not None})
    for key, value in tables.items():
        if value is None:
            del raw[key]
    with pytest.raises(ScenarioError) as error:
        parse_scenario(raw, "bad.toml")
    assert str(error.value).startswith(f"bad.toml: {field}:")


@pytest.mark.parametrize("where", ["start", "goal"])
def test_start_or_goal_within_clearance_of_an_obstacle_is_rejected(where):
    """A pose 10 cm from an obstacle's edge is inside a 15 cm clearance."""
    pose = {"x": 2.0, "y": 1.5, "theta_deg": 0.0}
    obstacle = {"x": 2.0, "y": 1.85, "radius": 0.25}
    scenario = parse_scenario(scenario_dict(**{where: pose}, obstacles=[obstacle]), "bad.toml")
    with pytest.raises(ScenarioError, match=rf"^bad.toml: {where}: .*obstacles\[0\]"):
        check_clearance(scenario, inflation=0.15, wall_margin=0.13)


def test_unreadable_and_malformed_files_are_named(tmp_path):
    with pytest.raises(ScenarioError, match="missing.toml: cannot read"):
        load_scenario(str(tmp_path / "missing.toml"))
    broken = tmp_path / "broken.toml"
    broken.write_text("name = 'x'\n[arena\n")
    with pytest.raises(ScenarioError, match="broken.toml: not valid TOML"):
        load_scenario(str(broken))


def test_obstacles_appear_in_the_compiled_model_at_their_place_and_size():
    scenario = parse_scenario(scenario_dict(obstacles=OBSTACLES), "unit.toml")
    model = build_model(scenario.world)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geoms = obstacle_geoms(model)
    assert len(geoms) == len(OBSTACLES)
    for geom, obstacle in zip(geoms, OBSTACLES):
        assert model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_CYLINDER
        assert model.geom_size[geom][0] == pytest.approx(obstacle["radius"])
        assert data.geom_xpos[geom][:2] == pytest.approx([obstacle["x"], obstacle["y"]])
        assert data.geom_xpos[geom][2] == pytest.approx(model.geom_size[geom][1])  # standing on the floor


def test_robot_starts_at_the_start_pose_and_floor_matches_arena():
    scenario = parse_scenario(
        scenario_dict(arena={"size": [5.0, 2.0]}, start={"x": 0.7, "y": 0.6, "theta_deg": 135.0}), "u.toml"
    )
    model = build_model(scenario.world)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    from sim.world.robot import resolve_ids
    from sim.world.state import true_pose

    assert true_pose(data, resolve_ids(model)) == pytest.approx([0.7, 0.6, math.radians(135.0)])
    floor = model.geom("floor")
    assert floor.size[:2] == pytest.approx([2.5, 1.0]) and data.geom_xpos[floor.id][:2] == pytest.approx([2.5, 1.0])


def test_models_compile_on_their_own():
    """robot.xml and scene.xml need no project code; the robot is a few kilograms with its own geometry."""
    robot = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    scene = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    assert scene.camera("overhead").id >= 0 and robot.nu == 2
    params = robot_params(robot)
    assert 1.0 < params.mass < 5.0
    assert params.wheel_radius == pytest.approx(0.035) and params.half_track == pytest.approx(0.08)


def test_tag_texture_is_regenerated_from_its_parameters():
    """The committed PNG that robot.xml loads is exactly what cv2.aruco makes; a scenario's tag id lands in the model."""
    committed = cv2.imread(str(ROBOT_XML.parent / "assets" / "tag36h11_0.png"))
    assert np.array_equal(committed, tag_image(TagConfig())[:, :, ::-1])
    model = build_model(parse_scenario(scenario_dict(robot={"tag_id": 7}), "u.toml").world)
    texture = model.texture(TAG_TEXTURE)
    pixels = model.tex_data[texture.adr[0] : texture.adr[0] + texture.width[0] * texture.height[0] * 3]
    expected = tag_image(TagConfig(id=7))
    assert np.array_equal(pixels.reshape(expected.shape), expected)


def test_a_partial_nested_table_keeps_the_rest_of_its_defaults():
    """[planner.pso] particles = 60 changes the swarm size only: topology and iterations stay the planner's."""
    scenario = parse_scenario(scenario_dict(planner={"pso": {"particles": 60}}), "u.toml")
    default = parse_scenario(scenario_dict(), "u.toml").planner.pso
    assert scenario.planner.pso.particles == 60
    assert scenario.planner.pso.topology == default.topology == "clusters"
    assert scenario.planner.pso.iterations == default.iterations
