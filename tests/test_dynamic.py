"""A world that moves: keyframed motion, mocap bodies in the physics and the camera, replanning from the estimate,
the safety layer, the summary's new figures and the recording's new entities, and the bad input they can be given."""

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import scenario_dict, timeless
from rrd import chunks, temporal_rows

import sim
from planner.path import densify
from sim.control.path import path_geometry
from sim.control.samson import PathController
from sim.loop.clearance import footprint_clearance
from sim.loop.planning import default_robot
from sim.loop.replanning import MovingWorld
from sim.scenario.parse import parse_scenario
from sim.world.config import Obstacle
from sim.world.motion import Movers, position, present, velocity

DIFFBOT = [sys.executable, "-m", "sim.cli"]
DYNAMIC = ("crossing", "box_drop", "door", "patrol", "head_on", "overtake")
WALK = ((0.0, 1.0, 1.0), (2.0, 3.0, 1.0))


@pytest.mark.parametrize(
    ("repeat", "t", "where", "speed"),
    [
        ("hold", 1.0, (2.0, 1.0), 1.0),
        ("hold", 5.0, (3.0, 1.0), 0.0),
        ("loop", 3.0, (2.0, 1.0), 1.0),
        ("pingpong", 3.0, (2.0, 1.0), -1.0),
        ("pingpong", 5.0, (2.0, 1.0), 1.0),
    ],
)
def test_keyframes_are_followed_linearly_and_repeated_as_asked(repeat, t, where, speed):
    obstacle = Obstacle(x=1.0, y=1.0, radius=0.1, motion=WALK, repeat=repeat)
    assert position(obstacle, t) == pytest.approx(where)
    assert velocity(obstacle, t) == pytest.approx((speed, 0.0))


def test_an_obstacle_is_absent_until_it_appears_and_before_its_first_keyframe_waits_there():
    late = Obstacle(x=1.0, y=1.0, radius=0.1, motion=((2.0, 1.0, 1.0), (4.0, 2.0, 1.0)), appears_s=1.5)
    assert not present(late, 1.0) and present(late, 1.5)
    assert position(late, 1.0) == (1.0, 1.0) and velocity(late, 1.0) == (0.0, 0.0)


def test_footprint_clearance_is_the_polygon_distance_and_negative_inside():
    robot = default_robot()
    pose = np.array([1.0, 1.0, 0.7])
    rng = np.random.default_rng(0)
    centres = pose[:2] + rng.uniform(-0.6, 0.6, (50, 2))
    radii = rng.uniform(0.01, 0.1, 50)
    # Brute force: the footprint's outline sampled densely, in the world frame.
    c, s = math.cos(pose[2]), math.sin(pose[2])
    outline = robot.footprint @ np.array([[c, s], [-s, c]]) + pose[:2]
    edges = [a + (b - a) * f for a, b in zip(outline, np.roll(outline, -1, 0)) for f in np.linspace(0, 1, 400)]
    for centre, radius in zip(centres, radii):
        gap = footprint_clearance(robot.footprint, pose, centre[None], np.array([radius]))
        nearest = min(np.hypot(*(np.array(edges) - centre).T))
        assert abs(abs(gap + radius) - nearest) < 2e-4
    assert footprint_clearance(robot.footprint, pose, pose[None, :2], np.array([0.01])) < -0.05


def test_the_safety_layer_sees_an_obstacle_coming_down_the_path_and_not_one_going_away():
    world = MovingWorld(sim.load_scenario("head_on"), default_robot(), 0.157)
    line = path_geometry(densify(np.array([[0.5, 1.5], [3.5, 1.5]]), 0.02))
    # At 4 s the walker is at x = 2.9 coming at 0.25 m/s; a robot at x = 2.4 going 0.35 m/s cannot stop short of it.
    gap, obstacle = world.danger(4.0, line, 1.9, 0.35, 0.01)
    assert obstacle == 0 and gap < world.stop_gap
    # Standing still there, with the walker 1.5 m off, nothing comes within reach while it would brake.
    assert world.danger(4.0, line, 0.4, 0.0, 0.01)[0] > world.release_gap
    # Once the walker has passed (at 13 s it is at x = 0.65, behind the robot), nothing ahead.
    assert world.danger(13.0, line, 1.9, 0.35, 0.01)[0] > 1.0


def test_with_nothing_moving_replanning_is_off_and_the_summary_says_so(short_run):
    _, summary = short_run
    assert summary["replans"] == 0 and summary["replan_time_s"] is None and summary["safety_stops"] == 0
    assert 0 < summary["min_clearance_m"] < 10


def test_head_on_planned_once_is_walked_into_and_the_clearance_goes_negative():
    summary = sim.run(sim.load_scenario("head_on", {"planner.replan": "never"}), seed=0).summary
    assert summary["status"] == "collision" and summary["safety_stops"] == 1 and summary["replans"] == 0
    assert summary["min_clearance_m"] <= 0.0


@pytest.mark.slow
@pytest.mark.parametrize("name", DYNAMIC)
def test_every_dynamic_scenario_fails_planned_once(name):
    """With replan = "never" each shipped dynamic scenario ends stopped for good or in a collision (the suite
    test shows each reaching its goal with replanning)."""
    summary = sim.run(sim.load_scenario(name, {"planner.replan": "never"}), seed=0).summary
    assert not summary["reached_goal"], summary["status"]
    assert summary["status"] in ("collision", "timeout")


class Recorder:
    """The shipped PSO, noting the start of every problem it is given."""

    def __init__(self, config) -> None:
        from planner.planners import PSOPlanner

        self.inner, self.starts = PSOPlanner(config), []

    def plan(self, problem, rng):
        self.starts.append(problem.start.copy())
        return self.inner.solve(problem, rng).path


class Bare:
    """A controller with the protocol only (no `follow`): replans reach it through reset()."""

    def __init__(self, config) -> None:
        self.inner, self.resets = PathController(config), 0

    @property
    def done(self) -> bool:
        return self.inner.done

    def reset(self, path, goal) -> None:
        self.resets += 1
        self.inner.reset(path, goal)

    def step(self, estimate, t):
        return self.inner.step(estimate, t)


def test_a_replan_starts_from_the_estimate_and_reaches_a_controller_without_follow_through_reset():
    scenario = sim.load_scenario("box_drop", {"camera.noise_std": 2.0})
    planner, controller = Recorder(scenario.planner), Bare(scenario.controller)
    result = sim.run(scenario, seed=0, planner=planner, controller=controller)
    summary, outcome = result.summary, result.outcome
    assert summary["reached_goal"] and not summary["collision"] and summary["replans"] >= 1
    assert controller.resets == 1 + summary["replans"]
    for start in planner.starts[1:]:
        rows = np.flatnonzero(np.all(np.isclose(outcome.estimates, start), axis=1))
        assert len(rows), "a replan's start is no estimate the controller had"
        assert not np.allclose(outcome.true_poses[rows[0]], start, atol=1e-6)


def test_a_dynamic_run_with_room_in_its_budget_gives_the_same_numbers_twice():
    scenario = sim.load_scenario("box_drop", {"planner.replan_budget_s": 5.0})
    first, second = (timeless(sim.run(scenario, seed=3).summary) for _ in range(2))
    for summary in (first, second):
        summary.pop("replan_time_s")
    assert first == second


def test_the_recording_holds_the_movers_each_plan_version_and_the_events(tmp_path):
    out = tmp_path / "run"
    result = subprocess.run([*DIFFBOT, "run", "box_drop", "--out", str(out)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    rows = temporal_rows(out / "run.rrd")
    assert rows["/world/obstacles/moving"] > 5
    assert rows["/world/plan"] >= 2  # the first plan at t = 0 and each replan's
    assert rows["/events/replans"] >= 1
    static_plan = [c for c in chunks(out / "run.rrd") if c.entity_path == "/world/plan" and c.is_static]
    assert not static_plan


@pytest.mark.parametrize(
    ("obstacle", "field", "words"),
    [
        (
            {"radius": 0.2, "motion": [[1.0, 2.0, 0.5], [1.0, 2.0, 2.5]]},
            "obstacles[0].motion[1]",
            "does not come after",
        ),
        ({"radius": 0.2, "motion": [[0.0, 2.0, 0.5], [4.0, 9.0, 2.5]]}, "obstacles[0].motion[1]", "outside the arena"),
        ({"radius": 0.2, "motion": [[0.0, 2.0, math.nan]]}, "obstacles[0].motion[0][2]", "finite"),
        ({"radius": 0.2, "motion": [[0.0, 2.0, 0.5]], "repeat": "loop"}, "obstacles[0].repeat", "single keyframe"),
        (
            {"radius": 0.2, "motion": [[0.0, 2.0, 0.5], [4.0, 2.0, 2.5]], "repeat": "bounce"},
            "obstacles[0].repeat",
            "one of",
        ),
        ({"radius": 0.2, "motion": [[0.0, 2.0, 0.5], [0.5, 2.0, 2.5]]}, "obstacles[0].motion[1]", "m/s"),
        (
            {"radius": 0.2, "motion": [[0.0, 1.0, 0.5], [1.0, 2.25, 0.5]], "repeat": "loop"},
            "obstacles[0].repeat",
            "a jump of 1.25 m",
        ),
        ({"radius": 0.2, "x": 2.0, "motion": [[0.0, 2.0, 0.5]]}, "obstacles[0].x", "drop x and y"),
        ({"x": 2.0, "y": 1.0, "radius": 0.2, "appears_s": -1.0}, "obstacles[0].appears_s", "[0, 3600]"),
    ],
)
def test_bad_motion_is_refused_naming_its_field(obstacle, field, words):
    with pytest.raises(sim.ScenarioError) as error:
        parse_scenario(scenario_dict(obstacles=[obstacle]), "unit.toml")
    assert f"unit.toml: {field}:" in str(error.value) and words in str(error.value)


def test_exactly_the_speed_limit_and_a_closed_loop_are_allowed():
    """2 m/s exactly however it rounds (0.2 to 0.8 m in 0.3 s is 2.0000000000000004 m/s), and a loop that ends where
    it starts."""
    motion = [[0.0, 0.2, 0.2], [0.3, 0.8, 0.2], [0.6, 0.2, 0.2]]
    scenario = parse_scenario(scenario_dict(obstacles=[{"radius": 0.1, "motion": motion, "repeat": "loop"}]), "u.toml")
    assert scenario.obstacles[0].repeat == "loop"


def test_an_obstacle_on_the_start_at_t0_and_a_budget_out_of_range_are_refused_by_the_cli(tmp_path):
    on_start = tmp_path / "on_start.toml"
    on_start.write_text(
        'name = "on_start"\n[arena]\nsize = [4.0, 3.0]\n[start]\nx = 1.0\ny = 1.5\ntheta_deg = 0.0\n'
        "[goal]\nx = 3.0\ny = 1.5\ntheta_deg = 0.0\n"
        "[[obstacles]]\nradius = 0.2\nmotion = [[0.0, 1.1, 1.5], [4.0, 2.0, 0.5]]\n"
    )
    result = subprocess.run([*DIFFBOT, "plan", str(on_start)], capture_output=True, text=True)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "start: is" in result.stderr and "obstacles[0] at t = 0" in result.stderr
    result = subprocess.run(
        [*DIFFBOT, "run", "crossing", "--set", "planner.replan_budget_s=10", "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2 and "planner.replan_budget_s" in result.stderr and "[0.005, 5]" in result.stderr
    assert not (tmp_path / "out").exists()


def test_the_camera_sees_the_box_once_it_is_put_down(tmp_path):
    """The last recorded frame of `box_drop` shows the box where it was put down (the obstacles' colour, not the
    floor's), and the same run with a box that never comes shows the floor there."""
    scenario = sim.load_scenario("box_drop")
    never = dataclasses.replace(
        scenario, obstacles=(dataclasses.replace(scenario.obstacles[0], appears_s=3600.0), *scenario.obstacles[1:])
    )
    pixels = []
    for k, variant in enumerate((scenario, never)):
        result = sim.run(variant, seed=0, out=tmp_path / str(k))
        with sim.Simulation(variant) as simulation:
            u, v = simulation.pinhole.project(np.array([[2.4, 1.5, variant.sim.obstacle_height]]))[0]
        pixels.append(result.outcome.last_frame[int(round(v)), int(round(u))].astype(int))
    assert np.abs(pixels[0] - pixels[1]).sum() > 60


@pytest.mark.parametrize("motion", [None, [[0.0, 2.0, 1.5], [10.0, 2.0, 1.6]]])
def test_a_tall_obstacle_that_never_appears_is_not_there_for_physics_or_the_camera(motion):
    """A 2 m cylinder on the straight way that appears only after the run: the robot drives through where it would
    stand without touching it, and the camera sees the tag in every frame (it waits wholly under the floor)."""
    obstacle = {"radius": 0.2, "appears_s": 3600.0, **({"x": 2.0, "y": 1.5} if motion is None else {"motion": motion})}
    raw = scenario_dict(obstacles=[obstacle], sim={"obstacle_height": 2.0})
    summary = sim.run(parse_scenario(raw, "tall.toml"), seed=0).summary
    assert summary["status"] == "goal reached" and summary["collision"] is False
    pose = summary["pose_estimate"]
    assert pose["detected"] == pose["frames"] > 0


def test_a_goal_on_the_start_in_a_moving_world_or_for_a_fleets_robot_is_reached_where_it_stands():
    """A goal at the start (position and heading): a path of one point, which the replanning checks, the safety layer
    and the fleet's bookkeeping take like any other (it raised argmin's ValueError as an internal error)."""
    crossing = sim.load_scenario("crossing")
    crossing = dataclasses.replace(crossing, goal=crossing.start)
    summary = sim.run(crossing, seed=0).summary
    assert summary["status"] == "goal reached" and summary["plan"]["length_m"] == 0.0
    fleet = sim.load_scenario("paper_three")
    first = fleet.robots[0]
    fleet = dataclasses.replace(fleet, robots=(dataclasses.replace(first, goal=first.start), *fleet.robots[1:]))
    summary = sim.run(fleet, seed=0).summary
    assert summary["status"] == "goal reached"
    assert [robot["status"] for robot in summary["robots"]] == ["goal reached"] * 3


def test_a_world_whose_only_way_is_shut_at_the_start_holds_the_robot_until_it_opens():
    """`door` with the door shut from the start until 3 s: no path at t = 0 is a hold on the start and replanning,
    not "no path" before the loop; the robot goes once the door is open and reaches the goal untouched."""
    scenario = sim.load_scenario("door")
    shut = ((0.0, 2.0, 1.5), (3.0, 2.0, 1.5), (5.0, 2.0, 2.6))
    door = dataclasses.replace(scenario.obstacles[-1], motion=shut, repeat="hold")
    summary = sim.run(dataclasses.replace(scenario, obstacles=(*scenario.obstacles[:-1], door)), seed=0).summary
    assert summary["status"] == "goal reached" and summary["collision"] is False
    assert summary["plan"]["length_m"] == 0.0 and summary["safety_stops"] == 1 and summary["replans"] >= 1
    assert summary["min_clearance_m"] > 0.0 and summary["sim_time_s"] > 4.0


def test_the_worlds_movers_at_once_are_each_movers_keyframes_bit_for_bit():
    """Movers works out every mover's place and velocity at once (padded keyframe arrays): over 40 random movers of
    each repeat, late or not, at 4000 times and at every keyframe's, the same bits as position(), velocity() and
    present() one by one."""
    rng = np.random.default_rng(0)
    obstacles = []
    for i in range(40):
        n = int(rng.integers(2, 8))
        times = np.maximum.accumulate(
            np.maximum(np.cumsum(rng.uniform(0.1, 2.0, n)) - 0.5 * (i % 2), 0) + 1e-3 * np.arange(n)
        )
        motion = tuple(zip(times.tolist(), rng.uniform(0, 4, n).tolist(), rng.uniform(0, 3, n).tolist()))
        obstacles.append(
            Obstacle(
                x=motion[0][1],
                y=motion[0][2],
                radius=0.1,
                motion=motion,
                repeat=("hold", "loop", "pingpong")[i % 3],
                appears_s=(0.0, 1.3)[i % 2],
            )
        )
    obstacles += [Obstacle(x=1.0, y=1.0, radius=0.2), Obstacle(x=2.0, y=1.0, radius=0.2, appears_s=2.0)]
    movers = Movers(tuple(obstacles), 0.2)
    keyframes = [k[0] for o in obstacles for k in o.motion]
    for t in [*np.linspace(0.0, 40.0, 4001).tolist(), *keyframes]:
        centres, velocities, here = movers.at(t)
        assert [tuple(c) for c in centres.tolist()] == [position(o, t) for o in obstacles]
        assert [tuple(v) for v in velocities.tolist()] == [velocity(o, t) for o in obstacles]
        assert here.tolist() == [present(o, t) for o in obstacles]
