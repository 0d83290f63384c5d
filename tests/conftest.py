"""Shared fixtures: scenarios built from dicts, the robot lifted off the floor, a world stepped in place."""

import os

# MuJoCo fixes its GL backend on first import: headless EGL unless the user chose otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")

import copy  # noqa: E402
import math  # noqa: E402

import mujoco  # noqa: E402
import pytest  # noqa: E402

from sim.scenario.model import Scenario
from sim.scenario.parse import parse_scenario  # noqa: E402
from sim.world.robot import ROBOT_XML  # noqa: E402

BASE = {
    "name": "unit",
    "arena": {"size": [4.0, 3.0]},
    "start": {"x": 1.0, "y": 1.5, "theta_deg": 0.0},
    "goal": {"x": 3.0, "y": 1.5, "theta_deg": 0.0},
    "obstacles": [],
}


def scenario_dict(**tables) -> dict:
    """The base scenario with whole tables replaced by `tables`."""
    raw = copy.deepcopy(BASE)
    raw.update(copy.deepcopy(tables))
    return raw


@pytest.fixture
def make_scenario():
    def make(**tables) -> Scenario:
        return parse_scenario(scenario_dict(**tables), "unit.toml")

    return make


def lifted_robot(*, timestep: float = 0.002, inductance: bool = True) -> mujoco.MjModel:
    """The robot bolted half a metre above the floor, wheels free to spin."""
    spec = mujoco.MjSpec.from_file(str(ROBOT_XML))
    spec.option.timestep = timestep
    spec.delete(spec.joint("root"))
    spec.body("chassis").pos = [0.0, 0.0, 0.5]
    if not inductance:
        for actuator in spec.actuators:
            actuator.dynprm[0] = 0.0
            actuator.actdim = 0
    return spec.compile()


def ring_toml(x: float, y: float) -> str:
    """[[obstacles]] tables for eight discs of 0.1 m around (x, y) at 0.45 m: the point is enclosed."""
    angles = [k * math.pi / 4 for k in range(8)]
    return "".join(
        f"[[obstacles]]\nx = {x + 0.45 * math.cos(a):.4f}\ny = {y + 0.45 * math.sin(a):.4f}\nradius = 0.1\n"
        for a in angles
    )


SHORT = dict(
    name="short",
    start={"x": 0.6, "y": 1.0, "theta_deg": 90.0},
    goal={"x": 2.0, "y": 1.4, "theta_deg": -45.0},
    obstacles=[{"x": 1.3, "y": 1.2, "radius": 0.15}],
)


def short_scenario(**tables) -> Scenario:
    """SHORT (0.6 m to the goal past one obstacle, a few seconds of sim time) with whole tables replaced or added."""
    return parse_scenario(scenario_dict(**SHORT, **tables), "short.toml")


# What the wall clock decides in a summary.json (or plan JSON), at any depth: the rest is number for number.
TIMINGS = frozenset({"plan_time_s", "wall_time_s", "real_time_factor", "timing"})


def timeless(document: dict) -> dict:
    """The document less its timings, at every depth (a fleet's robots' too)."""
    return {k: _timeless(v) for k, v in document.items() if k not in TIMINGS}


def fleet_numbers(summary: dict, *dropped: str) -> dict:
    """A fleet's summary.json less its timings, its robots' replan times (wall clock too) and the keys named: what
    two runs of the same fleet and seed agree on number for number."""
    robots = [{k: v for k, v in timeless(r).items() if k != "replan_time_s"} for r in summary["robots"]]
    return {**{k: v for k, v in timeless(summary).items() if k not in dropped}, "robots": robots}


def _timeless(value):
    if isinstance(value, dict):
        return timeless(value)
    if isinstance(value, list):
        return [_timeless(item) for item in value]
    return value


@pytest.fixture(scope="session")
def short_run(tmp_path_factory):
    """A short scenario run end to end once per session: (output directory, summary)."""
    from sim.loop.experiment import run

    out = tmp_path_factory.mktemp("short")
    return out, run(short_scenario(), seed=1, out=out).summary


# A calibration file as a lab keeps one (OpenCV FileStorage YAML): 640 x 480, a camera 3 m over (2, 1.5) looking down.
CALIBRATION_YAML = """%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
rotation: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., -1., 0., 0., 0., -1. ]
camera_position: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 2., 1.5, 3. ]
"""


@pytest.fixture
def cli(capsys, monkeypatch, tmp_path):
    """The `diffbot` command line called in this process (sim.cli.main, as the console script calls it), from
    tmp_path: cli(*args) -> (exit code, stdout, stderr). For what does not need a process of its own (bad input and
    its one line); what a process's start and end prove (signals, exit at teardown) is tested through one."""
    from sim.cli import main

    monkeypatch.chdir(tmp_path)

    def call(*args: str) -> tuple[int, str, str]:
        capsys.readouterr()
        code = main(list(args))
        out, err = capsys.readouterr()
        return code, out, err

    return call
