"""Several robots under one camera ([[robots]]): the scenario, the world with a body and a tag per robot, the
fleet's loop and its coordination, its summary, recording and TUIO stream, and the bad input it refuses."""

import copy
import json
import math
import re
import socket
import subprocess
import sys
import threading
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import fleet_numbers
from pythonosc.osc_server import BlockingOSCUDPServer
from pythontuio import TuioClient
from rrd import entities

import sim
from sim.loop.coordination import footprint_gap
from sim.loop.fleet import Fleet
from sim.loop.planning import default_robot
from sim.scenario.parse import load_scenario, parse_scenario
from sim.world.build import build_model, robots_touch_sensors, touch_sensors
from sim.world.robot import resolve_ids
from sim.world.state import true_pose

# Two robots a lane apart crossing a 3 x 2 m arena the opposite ways past one obstacle: a few seconds of sim time.
PAIR = {
    "name": "pair",
    "arena": {"size": [3.0, 2.0]},
    "robots": [
        {
            "name": "a",
            "tag_id": 3,
            "start": {"x": 0.5, "y": 0.6, "theta_deg": 0.0},
            "goal": {"x": 2.0, "y": 0.6, "theta_deg": 0.0},
        },
        {
            "name": "b",
            "tag_id": 7,
            "start": {"x": 2.5, "y": 1.4, "theta_deg": 180.0},
            "goal": {"x": 1.0, "y": 1.4, "theta_deg": 180.0},
            "controller": {"kind": "pure_pursuit"},
        },
    ],
    "obstacles": [{"x": 1.5, "y": 1.0, "radius": 0.1}],
    "planner": {"replan_budget_s": 5.0},
}


def pair(**changes) -> dict:
    raw = copy.deepcopy(PAIR)
    raw.update(changes)
    return raw


def test_each_robot_is_the_scenario_as_it_alone_sees_it():
    scenario = parse_scenario(pair(), "pair.toml")
    assert [r.name for r in scenario.robots] == ["a", "b"] and scenario.fleet.coordination == "prioritized"
    b = scenario.lane(1)
    assert (b.start.x, b.goal.x, b.robot.tag_id, b.controller.kind, b.robots) == (2.5, 1.0, 7, "pure_pursuit", ())
    assert scenario.lane(0).controller.kind == "samson" and scenario.robot.tag_id == 3
    assert [(p.prefix, p.tag_id) for p in scenario.world.others] == [("b/", 7)]


def test_the_world_holds_a_body_a_tag_and_sensors_per_robot():
    scenario = parse_scenario(pair(), "pair.toml")
    model = build_model(scenario.world)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    a, b = resolve_ids(model), resolve_ids(model, "b/")
    assert set(a.motors).isdisjoint(b.motors) and set(a.geoms.tolist()).isdisjoint(b.geoms.tolist())
    assert np.allclose(true_pose(data, b), [2.5, 1.4, np.pi]) and np.allclose(true_pose(data, a), [0.5, 0.6, 0.0])
    textures = [model.texture(i).name for i in range(model.ntex)]
    assert textures == ["tag", "b/tag"]
    size = [model.tex_height[i] * model.tex_width[i] * model.tex_nchannel[i] for i in range(2)]
    own = [model.tex_data[model.tex_adr[i] : model.tex_adr[i] + size[i]] for i in range(2)]
    assert size[0] == size[1] and (own[0] != own[1]).any()  # each robot wears its own marker
    assert len(touch_sensors(model)) == len(touch_sensors(model, "b/")) == 1
    assert list(robots_touch_sensors(model)) == [(0, 1)]


def test_footprint_gap_is_the_polygons_distance_and_negative_when_they_overlap():
    footprint = default_robot().footprint  # x from -0.09 to 0.09
    here = np.zeros(3)
    assert footprint_gap(footprint, here, np.array([0.3, 0.0, 0.0])) == pytest.approx(0.12, abs=1e-9)
    assert footprint_gap(footprint, here, np.array([0.18, 0.0, 0.0])) == pytest.approx(0.0, abs=1e-9)
    assert footprint_gap(footprint, here, np.array([0.1, 0.0, 0.3])) < -0.02


@pytest.fixture(scope="module")
def streamed(tmp_path_factory):
    """The pair run once to a folder, its TUIO stream read by python-tuio's client on loopback."""
    client = TuioClient(("127.0.0.1", 0))
    alive: list[tuple] = []
    sets: list[int] = []
    client.map(
        "/tuio/2Dobj",
        lambda address, kind, *args: (
            (alive if kind == "alive" else sets).append(args) if kind in ("alive", "set") else None
        ),
    )
    BlockingOSCUDPServer.__init__(client, ("127.0.0.1", 0), client)
    client.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    serving = threading.Thread(target=client.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    serving.start()
    out = tmp_path_factory.mktemp("pair")
    scenario = parse_scenario(pair(tuio={"address": f"127.0.0.1:{client.server_address[1]}"}), "pair.toml")
    result = sim.run(scenario, seed=0, out=out)
    client.shutdown()
    client.server_close()
    return out, result, alive, sets


def test_a_fleet_reaches_every_goal_and_says_so_robot_by_robot(streamed):
    out, result, _, _ = streamed
    summary = json.loads((out / "summary.json").read_text())
    assert summary == result.summary and result.ok
    assert summary["reached_goal"] and not summary["collision"] and summary["status"] == "goal reached"
    assert summary["coordination"] == "prioritized" and 0.0 < summary["min_separation_m"] < 1.0
    robots = {r["name"]: r for r in summary["robots"]}
    assert list(robots) == ["a", "b"] and robots["b"]["tag_id"] == 7 and robots["b"]["controller"] == "pure_pursuit"
    for robot in robots.values():
        assert robot["reached_goal"] and robot["final_error"]["position_m"] <= 0.01
        assert robot["pose_estimate"]["detected"] >= 0.95 * robot["pose_estimate"]["frames"]
        assert robot["min_clearance_m"] > 0.0
    assert summary["makespan_s"] == pytest.approx(max(r["sim_time_s"] for r in robots.values()))
    assert set(result.robots) == {"a", "b"} and result.robots["b"].summary == robots["b"]
    assert len(result.robots["a"].outcome.voltages) == len(result.robots["b"].outcome.voltages)


def test_a_fleets_recording_has_each_robot_under_its_name(streamed):
    out, _, _, _ = streamed
    found = entities(out / "run.rrd")
    for name in ("a", "b"):
        for part in ("true", "estimated", "fused", "plan"):
            assert f"/world/robots/{name}/{part}" in found
        assert f"/motors/{name}/left/voltage" in found and f"/world/camera/image/tags/{name}" in found
    assert "/world/camera/image" in found and "/fleet/separation" in found
    assert not {"/world/robot/true", "/motors/left/voltage"} & found
    assert (out / "plan.png").stat().st_size > 0


def test_tuio_sets_each_decoded_tag_and_alive_lists_every_one_in_view(streamed):
    _, result, alive, sets = streamed
    class_ids = {args[1] for args in sets}
    assert class_ids == {3, 7}
    frames = {r["name"]: r["pose_estimate"]["detected"] for r in result.summary["robots"]}
    assert len(sets) == frames["a"] + frames["b"]
    assert max(len(a) for a in alive) == 2


def test_the_same_fleet_and_seed_give_the_same_numbers(streamed):
    """The same numbers recorded and streamed or not (the replans' budget leaves room, so that none is cut short by
    a busy machine)."""

    _, result, _, _ = streamed
    plain = sim.run(parse_scenario(pair(), "pair.toml"), seed=0).summary
    assert fleet_numbers(plain, "rrd") == fleet_numbers(result.summary, "rrd")


def test_robots_after_the_first_yield_to_those_before_it_and_plan_round_their_paths():
    three = pair(
        robots=[
            *PAIR["robots"],
            {
                "name": "c",
                "tag_id": 9,
                "start": {"x": 0.5, "y": 1.0, "theta_deg": 0.0},
                "goal": {"x": 2.5, "y": 0.9, "theta_deg": 0.0},
            },
        ]
    )
    for coordination in ("prioritized", "replan"):
        scenario = parse_scenario({**three, "fleet": {"coordination": coordination}}, "three.toml")
        with Fleet(scenario) as fleet:
            fleet.reset(0)
            first, last = fleet.coordination.others(0, 0.0), fleet.coordination.others(2, 0.0)
        # At the start every robot stands still: planned round and stopped for, by all.
        assert last.planned.all() and last.guarded.all() and first.guarded.all()
        if coordination == "prioritized":  # c plans round where a's and b's paths take them
            assert all(track is not None and track.shape == (8, 2) for track in last.tracks)
            assert np.allclose(last.tracks[0][0], [0.5, 0.6], atol=1e-6) and first.tracks == (None, None)
        else:
            assert last.tracks == (None, None)


def test_a_touch_between_two_robots_ends_the_run_for_all():
    scenario = parse_scenario(pair(), "pair.toml")
    with Fleet(scenario) as fleet:
        fleet.reset(0)
        a, b = (lane.ids.qpos_root for lane in fleet.lanes)
        fleet.data.qpos[b : b + 3] = fleet.data.qpos[a] + 0.15, fleet.data.qpos[a + 1], fleet.data.qpos[a + 2]
        fleet.data.qpos[b + 3 : b + 7] = 1.0, 0.0, 0.0, 0.0
        mujoco.mj_forward(fleet.model, fleet.data)
        while not fleet.done:
            fleet.step()
        outcome = fleet.result()
    assert outcome.status == "collision" and outcome.collision and not outcome.reached_goal
    assert outcome.min_separation <= 0.0 and outcome.makespan_s is None
    assert [o.status for o in outcome.robots.values()] == ["collision", "collision"]


def _write(tmp_path: Path, raw: dict) -> Path:
    lines = [f'name = "{raw["name"]}"']
    for key, value in raw.items():
        if key not in ("name", "robots", "obstacles") and isinstance(value, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in value.items()]
    for key in ("robots", "obstacles"):
        for item in raw.get(key, []):
            lines.append(f"[[{key}]]")
            for k, v in item.items():
                shown = (
                    "{" + ", ".join(f"{a} = {json.dumps(b)}" for a, b in v.items()) + "}"
                    if isinstance(v, dict)
                    else json.dumps(v)
                )
                lines.append(f"{k} = {shown}")
    path = tmp_path / "fleet.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _robot(index: int, **changes) -> dict:
    return {**copy.deepcopy(PAIR["robots"][index]), **changes}


BAD = [
    (pair(robots=[_robot(0), _robot(1, name="a")]), "robots[1].name: 'a' is robots[0]'s already"),
    (pair(robots=[_robot(0), _robot(1, tag_id=3)]), "robots[1].tag_id: 3 is robots[0]'s already"),
    (pair(robots=[_robot(0, tag_id=587), _robot(1)]), "robots[0].tag_id: must be a whole number in [0, 586]"),
    (pair(robots=[_robot(0, name="a/b"), _robot(1)]), "robots[0].name: must be 1-40 letters"),
    (
        pair(robots=[_robot(0), _robot(1, start={"x": 0.6, "y": 0.7, "theta_deg": 0.0})]),
        "robots[1].start: overlaps robots[0] ('a') at the start",
    ),
    (
        pair(robots=[_robot(0), _robot(1, goal={"x": 2.1, "y": 0.8, "theta_deg": 0.0})]),
        "robots[1].goal: is 0.224 m from robots[0]'s ('a') goal, within the clearance",
    ),
    (
        pair(robots=[_robot(0), _robot(1, start={"x": 1.6, "y": 1.1, "theta_deg": 0.0})]),
        "robots[1].start: is 0.041 m from the edge of obstacles[0]",
    ),
    (pair(start={"x": 1.0, "y": 1.0, "theta_deg": 0.0}), "start: [[robots]] gives each robot its start and goal"),
    (pair(robot={"tag_id": 4}), "robot.tag_id: each [[robots]] table gives its robot's tag_id"),
    (pair(fleet={"coordination": "polite"}), "fleet.coordination: must be one of 'prioritized', 'replan'"),
    (pair(robots=[_robot(0, planner={"kind": "nope"}), _robot(1)]), "robots[0].planner.kind:"),
    (
        pair(robots=[_robot(0, goal={"x": 5.0, "y": 0.6, "theta_deg": 0.0}), _robot(1)]),
        "robots[0].goal: (5.0, 0.6) is outside the arena",
    ),
]


@pytest.mark.parametrize("raw, words", BAD, ids=[words.split(":")[0] for _, words in BAD])
def test_bad_fleets_are_refused_in_one_line_naming_the_field(cli, tmp_path, raw, words):
    code, out, err = cli("run", str(_write(tmp_path, raw)), "--out", str(tmp_path / "out"))
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_fleet_without_robots_and_the_options_a_fleet_does_not_take_are_refused(cli, tmp_path):
    code, _, err = cli("run", "paper", "--set", 'fleet.coordination="replan"', "--out", str(tmp_path / "o"))
    assert code == 2 and "fleet: coordinates several robots: give them as [[robots]] tables" in err
    path = _write(tmp_path, pair())
    for option, words in (
        ("--control=127.0.0.1:0", "--control: an external controller drives one robot"),
        ("--ros2-control", "--ros2-control: a ROS 2 node on /cmd_vel drives one robot"),
    ):
        code, _, err = cli("run", str(path), option, "--out", str(tmp_path / "o"))
        assert code == 2 and words in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_plan_prints_each_robots_plan_in_turn(cli, tmp_path):
    code, out, _ = cli("plan", str(_write(tmp_path, pair())), "--seed", "2")
    document = json.loads(out)
    assert code == 0 and document["coordination"] == "prioritized" and document["seed"] == 2
    assert [r["name"] for r in document["robots"]] == ["a", "b"]
    assert document["robots"][1]["start"] == {"x": 2.5, "y": 1.4, "theta_deg": 180.0}


def test_a_single_robot_scenario_is_no_fleet_and_a_fleet_is_no_simulation():
    assert not load_scenario("paper").is_fleet and load_scenario("paper").world.others == ()
    with pytest.raises(sim.ScenarioError, match=r"robots: a scenario with \[\[robots\]\] runs as a fleet"):
        sim.Simulation(parse_scenario(pair(), "pair.toml"))


# The figures: every shipped fleet scenario, five seeds (four_cross both ways).
FLEETS = [("corridor_swap", None), ("four_cross", None), ("four_cross", "prioritized"), ("paper_three", None)]


@pytest.mark.slow
@pytest.mark.parametrize("name, coordination", FLEETS)
def test_every_shipped_fleet_reaches_every_goal_over_five_seeds(name, coordination):
    scenario = load_scenario(name, None if coordination is None else {"fleet.coordination": coordination})
    for seed in range(5):
        summary = sim.run(scenario, seed=seed).summary
        assert summary["reached_goal"] and not summary["collision"], (seed, summary["status"])
        assert summary["min_separation_m"] > 0.0, seed
        for robot in summary["robots"]:
            estimate = robot["pose_estimate"]
            assert estimate["detected"] >= 0.95 * estimate["frames"], (seed, robot["name"])


def test_a_robot_with_no_path_is_named_and_nothing_looks_like_success(cli, tmp_path):
    ring = [
        {
            "x": round(1.0 + 0.45 * math.cos(k * math.pi / 4), 4),
            "y": round(1.4 + 0.45 * math.sin(k * math.pi / 4), 4),
            "radius": 0.1,
        }
        for k in range(8)
    ]
    code, _, err = cli("run", str(_write(tmp_path, pair(obstacles=ring))), "--out", str(tmp_path / "out"))
    assert code == 1 and err.strip().splitlines()[-1].startswith("diffbot: no path: robots[1] ('b'): ")
    assert not (tmp_path / "out" / "summary.json").exists()


def test_set_reaches_into_a_robots_table_by_its_index():
    from sim.scenario.overrides import apply

    raw = apply(pair(), {"robots[1].goal.x": 1.2, "robots[0].controller": {"kind": "pure_pursuit"}})
    scenario = parse_scenario(raw, "pair.toml")
    assert scenario.robots[1].goal.x == 1.2 and scenario.robots[0].controller_kind == "pure_pursuit"
    assert PAIR["robots"][1]["goal"]["x"] == 1.0  # the document it was given is left as it was
    for key, words in (
        ("robots[2].tag_id", "robots[2] is past the 2 the scenario has"),
        ("arena[0].size", "arena is not an array of tables"),
        ("robots[-1].goal.x", "'robots[-1]' is not a table's name or name[i]"),
    ):
        with pytest.raises(sim.ScenarioError, match=re.escape(words)):
            apply(pair(), {key: 1})


def test_a_corridor_one_robot_wide_holds_both_robots_and_the_cli_says_why(tmp_path):
    """corridor_swap narrowed to one robot's width under `prioritized`: the second robot has no path at the start and
    holds (not "no path" before the loop), the first is stopped by the safety layer in front of it; the run times out
    and the CLI's line names each robot's hold, not "the controller never finished"."""
    shipped = (Path(__file__).resolve().parent.parent / "models" / "scenarios" / "corridor_swap.toml").read_text()
    narrow = tmp_path / "narrow.toml"
    narrow.write_text(shipped.replace("size = [4.0, 1.2]", "size = [4.0, 0.62]").replace("y = 0.6,", "y = 0.31,"))
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim.cli",
            "run",
            str(narrow),
            "--out",
            str(tmp_path / "out"),
            "--record",
            "summary",
            "--set",
            "sim.timeout_base_s=4",
            "--set",
            "sim.timeout_per_m_s=1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert "robots[1] ('west'): timed out" in last and "no path to the goal" in last and "held since 0.00 s" in last
    assert "robots[0] ('east'): timed out" in last and "never finished" not in last
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [robot["status"] for robot in summary["robots"]] == ["timeout", "timeout"]
    assert summary["collision"] is False


@pytest.mark.parametrize(
    ("table", "words"),
    [
        ({"planner": {"kind": "mine:PlanRaises"}}, "robots[1] ('b'): planner 'mine:PlanRaises' raised ValueError"),
        ({"controller": {"kind": "mine:StepRaises"}}, "robots[1] ('b'): controller 'mine:StepRaises' raised"),
    ],
)
def test_a_fleet_robots_failing_plug_in_is_named_by_its_index(cli, tmp_path, table, words):
    """Robot b's own planner or controller raises: exit 1, the last line names robots[1] ('b') and the plug-in."""
    (tmp_path / "mine.py").write_text(
        "class PlanRaises:\n    def plan(self, problem, rng):\n        raise ValueError('no idea')\n\n"
        "class StepRaises:\n    done = False\n\n    def reset(self, path, goal):\n        pass\n\n"
        "    def step(self, estimate, t):\n        raise RuntimeError('lost')\n"
    )
    raw = pair()
    raw["robots"][1] = {**{k: v for k, v in raw["robots"][1].items() if k != "controller"}, **table}
    code, _, err = cli("run", str(_write(tmp_path, raw)), "--out", str(tmp_path / "out"), "--quiet")
    assert code == 1 and words in err.strip().splitlines()[-1]
