"""Scenario files (TOML, contract): parsed into frozen dataclasses, every bad input named by field and file."""

import dataclasses
import math
import os
import re
import stat
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal

from planner import PlannerConfig
from planner.bounds import BoundsError, describe, ranges
from sim.camera.calibration import CalibrationError, read_calibration
from sim.camera.config import CALIBRATION_SOURCES, CameraConfig
from sim.camera.detector import DetectorConfig
from sim.camera.tag import TAG_IDS
from sim.control.estimator import EstimatorConfig
from sim.control.odometry import OdometryConfig
from sim.control.plugins import PluginError, make_controller, make_planner
from sim.control.samson import ControllerConfig
from sim.control.wheel_pi import WheelControlConfig
from sim.links.tuio import TuioConfig
from sim.outputs.ros2 import Ros2Config
from sim.scenario.model import (
    GOAL_TOLERANCE_DEG,
    GOAL_TOLERANCE_M,
    Expectations,
    FleetConfig,
    FleetRobot,
    Scenario,
    ScenarioError,
)
from sim.scenario.overrides import apply
from sim.world.config import REPEATS, MotorConfig, Obstacle, Pose, RobotConfig, SimConfig
from sim.world.robot import MODELS_DIR

SCENARIOS_DIR = MODELS_DIR / "scenarios"
DEFAULT_SCENARIO = "paper"
# A scenario file is a page of text; this is a thousand times that, and far below what could hurt.
MAX_SCENARIO_BYTES = 1 << 20
MAX_OBSTACLES = 200  # the exact planner's tangent graph grows with the square of this
ARENA_RANGE_M = (0.5, 50.0)  # a robot 0.2 m across needs half a metre; 50 m is a sports hall
THETA_RANGE_DEG = (-360.0, 360.0)
TOLERANCE_RANGE_M, TOLERANCE_RANGE_DEG = (1e-4, 1.0), (0.01, 180.0)
RADIUS_RANGE_M = (1e-3, 10.0)
APPEARS_RANGE_S = (0.0, 3600.0)
MAX_KEYFRAMES = 1000
MAX_OBSTACLE_SPEED = 2.0  # m/s: a person walking briskly; the robot's own top speed is a fraction of it
LOOP_CLOSED_M = 1e-6  # m: how near a loop's last keyframe must come to its first, which it wraps to at once
SHIPPED_NAME = re.compile(r"^[A-Za-z0-9_-]{1,100}$")
# A fleet's robots: names that can be entity paths and folder names, and as many as one camera usefully tracks.
ROBOT_NAME = re.compile(r"^[A-Za-z0-9_-]{1,40}$")
MAX_ROBOTS = 16


OPTION_TABLES: dict[str, type] = {
    "robot": RobotConfig,
    "motors": MotorConfig,
    "camera": CameraConfig,
    "planner": PlannerConfig,
    "controller": ControllerConfig,
    "sim": SimConfig,
    "detector": DetectorConfig,
    "estimator": EstimatorConfig,
    "wheel_control": WheelControlConfig,
    "odometry": OdometryConfig,
    "tuio": TuioConfig,
    "ros2": Ros2Config,
    "fleet": FleetConfig,
}
REQUIRED = ("name", "arena", "start", "goal")  # start and goal: unless [[robots]] gives each robot's


def resolve_path(name_or_path: str) -> Path:
    """A path to a .toml file, or the name of one in models/scenarios/."""
    path = Path(name_or_path)
    try:
        exists = path.exists()
    except (OSError, ValueError):  # a name too long for the file system, a NUL byte
        exists = False
    if path.suffix == ".toml" or exists or not SHIPPED_NAME.match(name_or_path):
        return path
    return SCENARIOS_DIR / f"{name_or_path}.toml"


def load_scenario(name_or_path: str = DEFAULT_SCENARIO, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario, with dotted keys set over the file's (`--set`); raises ScenarioError naming
    the file and field."""
    path, raw = read_scenario(name_or_path)
    if overrides:
        raw = apply(raw, overrides)
    return parse_scenario(raw, str(path))


def read_scenario(name_or_path: str) -> tuple[Path, dict[str, Any]]:
    """The scenario's file and its decoded TOML document, not yet validated."""
    path = resolve_path(str(name_or_path))
    shown = _shown(path)
    try:
        return path, tomllib.loads(read_scenario_text(path, shown))
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{shown}: not valid TOML ({error})") from None
    except RecursionError:
        raise ScenarioError(f"{shown}: not valid TOML (nested too deeply)") from None


def read_scenario_text(path: Path, shown: str) -> str:
    """The file's text: a regular file of at most MAX_SCENARIO_BYTES, UTF-8. Never opens a device or a FIFO,
    so /dev/zero cannot fill the memory and a FIFO with no writer cannot block."""
    try:
        info = os.stat(path)
    except (OSError, ValueError) as error:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else str(error)
        raise ScenarioError(f"{shown}: cannot read scenario file ({reason})") from None
    if not stat.S_ISREG(info.st_mode):
        kind = "a directory" if stat.S_ISDIR(info.st_mode) else "not a regular file"
        raise ScenarioError(f"{shown}: cannot read scenario file ({kind})")
    try:
        with open(path, "rb") as handle:
            data = handle.read(MAX_SCENARIO_BYTES + 1)
    except OSError as error:
        raise ScenarioError(f"{shown}: cannot read scenario file ({error.strerror or error})") from None
    if len(data) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{shown}: larger than {MAX_SCENARIO_BYTES // 1024} KiB: not a scenario file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ScenarioError(f"{shown}: not UTF-8 text (byte {error.start})") from None


def _shown(path: Path) -> str:
    """The path as messages show it: whole, unless it is absurdly long."""
    text = str(path)
    return text if len(text) <= 160 else f"{text[:100]}...({len(text)} characters)"


def parse_scenario(raw: dict[str, Any], source: str) -> Scenario:
    """Validate a decoded TOML document against the contract's scenario format."""
    fail = _failer(source)
    known = set(REQUIRED) | {"obstacles", "expect", "robots"} | set(OPTION_TABLES)
    for key in raw:
        if key not in known:
            fail(key, f"unknown key (expected one of: {', '.join(sorted(known))})")
    fleet = "robots" in raw
    if fleet:
        for key in ("start", "goal"):
            if key in raw:
                fail(key, "[[robots]] gives each robot its start and goal: drop [start] and [goal]")
        shared = raw.get("robot")
        if isinstance(shared, dict) and "tag_id" in shared:
            fail("robot.tag_id", "each [[robots]] table gives its robot's tag_id: drop it from [robot]")
    elif "fleet" in raw:
        fail("fleet", "coordinates several robots: give them as [[robots]] tables")
    for key in REQUIRED:
        if key not in raw and not (fleet and key in ("start", "goal")):
            fail(key, "is required")
    name = raw["name"]
    if not isinstance(name, str) or not name.strip() or len(name) > 200 or not name.isprintable():
        fail("name", "must be a non-empty printable string of at most 200 characters")
    arena = _table(raw, "arena", fail)
    _no_unknown(arena, {"size"}, "arena", fail)
    if "size" not in arena:
        fail("arena.size", "is required")
    size = arena["size"]
    if not isinstance(size, list) or len(size) != 2:
        fail("arena.size", "must be a list of two lengths [x, y] in metres")
    size_x, size_y = (
        _ranged(v, f"arena.size[{i}]", fail, *ARENA_RANGE_M, "m; the robot needs half a metre, 50 m is a hall")
        for i, v in enumerate(size)
    )
    robots = _robots(raw["robots"], fail) if fleet else ()
    if fleet:
        first = robots[0]
        start, goal, tolerance_m, tolerance_deg = (
            first.start,
            first.goal,
            first.goal_tolerance_m,
            first.goal_tolerance_deg,
        )
    else:
        start = _pose(_table(raw, "start", fail), "start", fail)
        goal, tolerance_m, tolerance_deg = _goal(_table(raw, "goal", fail), "goal", fail)
    obstacles_raw = raw.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        fail("obstacles", "must be an array of tables ([[obstacles]])")
    if len(obstacles_raw) > MAX_OBSTACLES:
        fail(
            "obstacles",
            f"at most {MAX_OBSTACLES} (the exact planner's graph grows with their square), not {len(obstacles_raw)}",
        )
    obstacles = tuple(
        _obstacle(item, f"obstacles[{i}]", fail, (size_x, size_y)) for i, item in enumerate(obstacles_raw)
    )
    for i, obstacle in enumerate(obstacles):
        # Nearest point of the arena to the centre: an obstacle that does not reach it is a mistake, not scenery.
        gap = math.hypot(obstacle.x - min(max(obstacle.x, 0.0), size_x), obstacle.y - min(max(obstacle.y, 0.0), size_y))
        if gap >= obstacle.radius:
            fail(
                f"obstacles[{i}]",
                f"({obstacle.x}, {obstacle.y}) radius {obstacle.radius} lies wholly outside the arena",
            )
    options = {
        key: _config(cls(), _table(raw, key, fail) if key in raw else {}, key, fail)
        for key, cls in OPTION_TABLES.items()
    }
    kinds = {options["planner"].kind, *(r.planner_kind for r in robots)}
    if isinstance(raw.get("planner"), dict) and "ompl" in raw["planner"] and "ompl" not in kinds:
        fail(
            "planner.ompl",
            f'configures kind = "ompl" alone, and planner.kind is {options["planner"].kind!r}: set kind = "ompl", '
            "or drop [planner.ompl]",
        )
    placed = [
        (f"robots[{i}].{key}", pose)
        for i, r in enumerate(robots)
        for key, pose in (("start", r.start), ("goal", r.goal))
    ]
    for key, pose in placed or [("start", start), ("goal", goal)]:
        if not (0.0 <= pose.x <= size_x and 0.0 <= pose.y <= size_y):
            fail(key, f"({pose.x}, {pose.y}) is outside the arena [0, {size_x}] x [0, {size_y}]")
    if fleet:  # [robot] is the body they share; each robot wears its own tag
        options["robot"] = dataclasses.replace(options["robot"], tag_id=robots[0].tag_id)
    _check_rates(options["controller"], options["sim"], fail)
    options["camera"] = _resolve_calibration(options["camera"], Path(source).resolve().parent, fail)
    expect = _expectations(_table(raw, "expect", fail) if "expect" in raw else {}, fail)
    scenario = Scenario(
        expect=expect,
        name=name,
        source=source,
        arena_size=(size_x, size_y),
        start=start,
        goal=goal,
        obstacles=obstacles,
        goal_tolerance_m=tolerance_m,
        goal_tolerance_deg=tolerance_deg,
        robots=robots,
        **options,
    )
    _check_plugins(scenario, fail)
    for i, r in enumerate(robots):
        if r.planner_kind is not None or r.controller_kind is not None:
            _check_plugins(scenario.lane(i), _failer(source, f"robots[{i}]."))
    return scenario


def _goal(table: dict[str, Any], where: str, fail) -> tuple[Pose, float, float]:
    """A goal pose with its tolerances (m, deg), the defaults where the table gives none."""
    table = dict(table)
    tolerance_m = _ranged(
        table.pop("tolerance_m", GOAL_TOLERANCE_M), f"{where}.tolerance_m", fail, *TOLERANCE_RANGE_M, "m"
    )
    tolerance_deg = _ranged(
        table.pop("tolerance_deg", GOAL_TOLERANCE_DEG), f"{where}.tolerance_deg", fail, *TOLERANCE_RANGE_DEG, "deg"
    )
    return _pose(table, where, fail, extra=("tolerance_m", "tolerance_deg")), tolerance_m, tolerance_deg


def _robots(value: Any, fail) -> tuple[FleetRobot, ...]:
    """[[robots]]: 1 to MAX_ROBOTS tables of name, tag_id, start, goal, and optionally planner = {kind = ...} and
    controller = {kind = ...}; names and tag ids each the fleet's own. (Where they stand against one another and
    the obstacles needs the robot's size: sim/scenario/validate.py checks it.)"""
    if not isinstance(value, list) or not value or not all(isinstance(item, dict) for item in value):
        fail("robots", "must be an array of tables ([[robots]]), one per robot")
    if len(value) > MAX_ROBOTS:
        fail("robots", f"at most {MAX_ROBOTS} robots under one camera, not {len(value)}")
    robots = []
    for i, item in enumerate(value):
        where = f"robots[{i}]"
        _no_unknown(item, {"name", "tag_id", "start", "goal", "planner", "controller"}, where, fail)
        for key in ("name", "tag_id", "start", "goal"):
            if key not in item:
                fail(f"{where}.{key}", "is required")
        name = item["name"]
        if not isinstance(name, str) or not ROBOT_NAME.match(name):
            fail(
                f"{where}.name",
                f"must be 1-40 letters, digits, '_' or '-' (it names entities and folders), not {name!r}",
            )
        tag_id = item["tag_id"]
        if isinstance(tag_id, bool) or not isinstance(tag_id, int) or not 0 <= tag_id < TAG_IDS:
            fail(
                f"{where}.tag_id",
                f"must be a whole number in [0, {TAG_IDS - 1}] (AprilTag 36h11 has {TAG_IDS} markers), not {tag_id!r}",
            )
        kinds = {}
        for key in ("planner", "controller"):
            if key in item:
                table = item[key]
                if not isinstance(table, dict) or set(table) != {"kind"} or not isinstance(table["kind"], str):
                    fail(f"{where}.{key}", f'must be a table with only a kind (e.g. {{kind = "exact"}}), not {table!r}')
                kinds[key] = table["kind"]
        goal, tolerance_m, tolerance_deg = _goal(_table(item, "goal", _prefixed(fail, where)), f"{where}.goal", fail)
        robots.append(
            FleetRobot(
                name=name,
                tag_id=tag_id,
                start=_pose(_table(item, "start", _prefixed(fail, where)), f"{where}.start", fail),
                goal=goal,
                goal_tolerance_m=tolerance_m,
                goal_tolerance_deg=tolerance_deg,
                planner_kind=kinds.get("planner"),
                controller_kind=kinds.get("controller"),
            )
        )
    for key in ("name", "tag_id"):
        seen: dict[Any, int] = {}
        for i, r in enumerate(robots):
            value = getattr(r, key)
            if value in seen:
                fail(f"robots[{i}].{key}", f"{value!r} is robots[{seen[value]}]'s already: each robot needs its own")
            seen[value] = i
    return tuple(robots)


def _prefixed(fail, where: str):
    """A failer whose field names are under `where`."""
    return lambda key, problem: fail(f"{where}.{key}", problem)


def _resolve_calibration(camera: CameraConfig, base_dir: Path, fail) -> CameraConfig:
    """A calibration file named by the scenario, found next to the scenario's file or else in the current folder,
    read now (so a bad one is bad input before anything runs) and kept by its absolute path."""
    if camera.calibration in CALIBRATION_SOURCES:
        return camera
    named = Path(camera.calibration).expanduser()
    candidates = [named] if named.is_absolute() else [base_dir / named, Path.cwd() / named]
    path = next((c for c in candidates if c.exists()), candidates[0])
    try:
        calibration = read_calibration(path)
    except CalibrationError as error:
        fail("camera.calibration", f'{error} ("truth", "board" or an OpenCV YAML file)')
    if (calibration.width, calibration.height) != (camera.width, camera.height):
        fail(
            "camera.calibration",
            f"{path} is for {calibration.width} x {calibration.height} images, the camera makes "
            f"{camera.width} x {camera.height}",
        )
    return dataclasses.replace(camera, calibration=str(path.resolve()))


def _check_rates(controller: ControllerConfig, sim: SimConfig, fail) -> None:
    """The control period must be a whole number of physics steps: rounding it would change the rate silently."""
    steps = 1.0 / (controller.rate_hz * sim.timestep)
    if abs(steps - round(steps)) > 1e-6 * steps or round(steps) < 1:
        fail(
            "controller.rate_hz",
            f"{controller.rate_hz:g} Hz is not a whole number of sim.timestep {sim.timestep:g} s steps "
            f"({steps:.4g} steps a period)",
        )


def _check_plugins(scenario: Scenario, fail) -> None:
    """A `kind` must name a shipped planner or controller, or a `module:attr` that loads."""
    for key, make, config in (
        ("planner.kind", make_planner, scenario.planner),
        ("controller.kind", make_controller, scenario.controller),
    ):
        try:
            make(config, scenario.base_dir)
        except PluginError as error:
            fail(key, str(error))


def _failer(source: str, prefix: str = "") -> typing.Callable[[str, str], typing.NoReturn]:
    def fail(where: str, problem: str) -> typing.NoReturn:
        raise ScenarioError(f"{source}: {prefix}{where}: {problem}")

    return fail


def _table(raw: dict[str, Any], key: str, fail) -> dict[str, Any]:
    value = raw.get(key)
    if not isinstance(value, dict):
        fail(key, "must be a table")
    return value


def _no_unknown(table: dict[str, Any], allowed: set[str], where: str, fail) -> None:
    for key in table:
        if key not in allowed:
            fail(f"{where}.{key}", f"unknown key (expected one of: {', '.join(sorted(allowed))})")


def _number(value: Any, where: str, fail, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        fail(where, f"must be a number, not {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        fail(where, f"must be finite, not {value}")
    if positive and value <= 0:
        fail(where, f"must be positive, not {value}")
    if nonnegative and value < 0:
        fail(where, f"must not be negative, not {value}")
    return float(value)


def _expectations(table: dict[str, Any], fail) -> Expectations:
    """[expect]: booleans for the outcome, non-negative limits for the figures."""
    names = {f.name for f in dataclasses.fields(Expectations)}
    _no_unknown(table, names, "expect", fail)
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key in ("reached_goal", "collision"):
            if not isinstance(value, bool):
                fail(f"expect.{key}", f"must be true or false, not {value!r}")
            values[key] = value
        else:
            values[key] = _ranged(
                value, f"expect.{key}", fail, 0.0, 1e6 if key != "detected_fraction_min" else 1.0, "a limit"
            )
    return Expectations(**values)


def _ranged(value: Any, where: str, fail, lo: float, hi: float, why: str) -> float:
    """A number in [lo, hi], with the reason in the message when it is not."""
    number = _number(value, where, fail)
    if not lo <= number <= hi:
        fail(where, f"must lie in [{lo:g}, {hi:g}] ({why}), not {number:g}")
    return number


def _pose(table: dict[str, Any], where: str, fail, extra: tuple[str, ...] = ()) -> Pose:
    if any(key not in {"x", "y", "theta_deg"} for key in table):
        _no_unknown(table, {"x", "y", "theta_deg", *extra}, where, fail)
    for key in ("x", "y", "theta_deg"):
        if key not in table:
            fail(f"{where}.{key}", "is required")
    values = {key: _number(table[key], f"{where}.{key}", fail) for key in ("x", "y")}
    values["theta_deg"] = _ranged(table["theta_deg"], f"{where}.theta_deg", fail, *THETA_RANGE_DEG, "deg")
    return Pose(x=values["x"], y=values["y"], theta=math.radians(values["theta_deg"]))


def _obstacle(item: Any, where: str, fail, arena: tuple[float, float]) -> Obstacle:
    if not isinstance(item, dict):
        fail(where, "must be a table with x, y, radius (or motion, radius)")
    _no_unknown(item, {"x", "y", "radius", "motion", "repeat", "appears_s"}, where, fail)
    if "motion" in item:
        for key in ("x", "y"):
            if key in item:
                fail(f"{where}.{key}", "motion gives a moving obstacle's positions: drop x and y")
        required = ("radius",)
    else:
        if "repeat" in item:
            fail(f"{where}.repeat", "repeats a motion: give motion = [[t, x, y], ...] keyframes")
        required = ("x", "y", "radius")
    for key in required:
        if key not in item:
            fail(f"{where}.{key}", "is required")
    radius = _ranged(item["radius"], f"{where}.radius", fail, *RADIUS_RANGE_M, "m")
    appears = _ranged(item.get("appears_s", 0.0), f"{where}.appears_s", fail, *APPEARS_RANGE_S, "s of sim time")
    if "motion" not in item:
        x, y = _number(item["x"], f"{where}.x", fail), _number(item["y"], f"{where}.y", fail)
        return Obstacle(x=x, y=y, radius=radius, appears_s=appears)
    motion = _motion(item["motion"], f"{where}.motion", fail, arena)
    repeat = item.get("repeat", "hold")
    if repeat not in REPEATS:
        fail(f"{where}.repeat", f"must be one of {', '.join(map(repr, REPEATS))}, not {repeat!r}")
    if "repeat" in item and len(motion) < 2:
        fail(f"{where}.repeat", "a single keyframe does not move: give two or more to repeat")
    gap = math.hypot(motion[-1][1] - motion[0][1], motion[-1][2] - motion[0][2])
    if repeat == "loop" and gap > LOOP_CLOSED_M:
        fail(
            f"{where}.repeat",
            f'"loop" goes from the last keyframe back to the first at once, a jump of {gap:.3g} m here: end the '
            'keyframes where they start, or use "pingpong"',
        )
    x, y = motion[0][1], motion[0][2]
    return Obstacle(x=x, y=y, radius=radius, motion=motion, repeat=repeat, appears_s=appears)


def _motion(value: Any, where: str, fail, arena: tuple[float, float]) -> tuple[tuple[float, float, float], ...]:
    """Keyframes [[t s, x m, y m], ...]: times from 0 up, strictly increasing; every centre inside the arena; no
    faster between two than MAX_OBSTACLE_SPEED."""
    if not isinstance(value, list) or not 1 <= len(value) <= MAX_KEYFRAMES:
        fail(where, f"must be a list of 1 to {MAX_KEYFRAMES} keyframes [t, x, y]")
    keyframes = []
    for k, frame in enumerate(value):
        if not isinstance(frame, list) or len(frame) != 3:
            fail(f"{where}[{k}]", f"must be a keyframe [t_s, x_m, y_m], not {frame!r}")
        t, x, y = (_number(v, f"{where}[{k}][{j}]", fail) for j, v in enumerate(frame))
        if not (0.0 <= x <= arena[0] and 0.0 <= y <= arena[1]):
            fail(f"{where}[{k}]", f"({x:g}, {y:g}) is outside the arena [0, {arena[0]:g}] x [0, {arena[1]:g}]")
        if k == 0 and t < 0:
            fail(f"{where}[0]", f"time {t:g} s is before the run starts (0 s)")
        if keyframes:
            t0, x0, y0 = keyframes[-1]
            if t <= t0:
                fail(f"{where}[{k}]", f"time {t:g} s does not come after the keyframe before it ({t0:g} s)")
            speed = math.hypot(x - x0, y - y0) / (t - t0)
            if speed > MAX_OBSTACLE_SPEED * (1.0 + 1e-9):  # the limit itself is allowed, whatever its rounding
                fail(
                    f"{where}[{k}]",
                    f"{speed:.3g} m/s from the keyframe before it, over {MAX_OBSTACLE_SPEED:g} m/s (a person walking)",
                )
        keyframes.append((t, x, y))
    return tuple(keyframes)


def _config(base: Any, table: dict[str, Any], where: str, fail) -> Any:
    """The config dataclass `base` with the table's values replacing its own: known keys only, each of its type.

    A nested config (a field that is itself a dataclass) is a sub-table, applied over base's own value.
    Numbers must be finite; each config's own ranges (planner/bounds.py) are checked when it is made.
    """
    cls = type(base)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    _no_unknown(table, set(fields), where, fail)
    hints = typing.get_type_hints(cls)
    values = {}
    for key, value in table.items():
        if dataclasses.is_dataclass(hints[key]):
            if not isinstance(value, dict):
                fail(f"{where}.{key}", "must be a table")
            values[key] = _config(getattr(base, key), value, f"{where}.{key}", fail)
        else:
            values[key] = _typed(value, hints[key], fields[key].metadata, f"{where}.{key}", fail)
    try:
        return dataclasses.replace(base, **values)
    except BoundsError as error:
        fail(f"{where}.{error.field}", error.problem)
    except ValueError as error:
        fail(where, str(error))


def _typed(value: Any, hint: Any, metadata: typing.Mapping[str, Any], where: str, fail) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):  # `X | None`: TOML has no null, so a value is an X
        (hint,) = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        origin = typing.get_origin(hint)
    if origin is Literal:
        choices = typing.get_args(hint)
        if value not in choices:
            fail(where, f"must be one of {', '.join(map(repr, choices))}, not {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            fail(where, f"must be true or false, not {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            fail(where, f"must be a string, not {value!r}")
        return value
    if origin in (tuple, types.GenericAlias) or origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list) or len(value) != len(args):
            fail(where, f"must be a list of {len(args)} values")
        return tuple(_typed(v, a, metadata, f"{where}[{i}]", fail) for i, (v, a) in enumerate(zip(value, args)))
    number = _number(value, where, fail)
    if hint is int:
        if isinstance(value, float) and not value.is_integer():
            fail(where, f"must be a whole number, not {value}")
        return int(number)
    return number


def range_rows() -> list[tuple[str, str, str]]:
    """(key, interval, reason) of every bounded number a scenario file may set, as the README lists them."""
    rows = [
        ("arena.size", describe(*ARENA_RANGE_M, False, False), "m; the robot needs half a metre, 50 m is a hall"),
        ("start/goal.theta_deg", describe(*THETA_RANGE_DEG, False, False), "deg"),
        ("goal.tolerance_m", describe(*TOLERANCE_RANGE_M, False, False), "m: the testbed's verdict on the goal"),
        ("goal.tolerance_deg", describe(*TOLERANCE_RANGE_DEG, False, False), "deg"),
        (
            "obstacles[].radius",
            describe(*RADIUS_RANGE_M, False, False),
            f"m; at most {MAX_OBSTACLES}, each reaching into the arena",
        ),
        ("obstacles[].appears_s", describe(*APPEARS_RANGE_S, False, False), "s of sim time; absent until then"),
        (
            "obstacles[].motion",
            f"1-{MAX_KEYFRAMES} keyframes",
            f"[t, x, y]: t from 0, increasing; centres in the arena; at most {MAX_OBSTACLE_SPEED:g} m/s between two",
        ),
    ]
    for table, cls in OPTION_TABLES.items():
        for name, interval, why in ranges(cls):
            rows.append((f"{table}.{name}", interval, why))
        for f in dataclasses.fields(cls):
            nested = typing.get_type_hints(cls)[f.name]
            if dataclasses.is_dataclass(nested):
                rows += [(f"{table}.{f.name}.{name}", interval, why) for name, interval, why in ranges(nested)]
    return rows
