"""A scenario as the testbed holds it: the world, every part's configuration, and what a suite expects of a run."""

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from planner import PlannerConfig
from planner.bounds import check_bounds
from sim.camera.config import CameraConfig
from sim.camera.detector import DetectorConfig
from sim.control.estimator import EstimatorConfig
from sim.control.odometry import OdometryConfig
from sim.control.samson import ControllerConfig
from sim.control.wheel_pi import WheelControlConfig
from sim.errors import BadInput
from sim.links.tuio import TuioConfig
from sim.outputs.ros2 import Ros2Config
from sim.world.config import MotorConfig, Obstacle, Placement, Pose, RobotConfig, SimConfig, World

# The testbed's own judgement of "goal reached" (contract): the true final pose within these of the goal.
GOAL_TOLERANCE_M, GOAL_TOLERANCE_DEG = 0.01, 2.0


class ScenarioError(BadInput):
    """A scenario that cannot be used; the message names the file and the field."""

    prefix = "bad scenario: "


@dataclass(frozen=True, kw_only=True)
class Expectations:
    """What `diffbot suite` holds a run of this scenario to ([expect]); None: not checked."""

    reached_goal: bool | None = None
    collision: bool | None = None
    final_position_m_max: float | None = None
    final_heading_deg_max: float | None = None
    cross_track_rms_m_max: float | None = None
    fused_position_rms_m_max: float | None = None
    detected_fraction_min: float | None = None
    min_clearance_m_min: float | None = None
    max_tilt_deg_max: float | None = None  # the body's largest pitch or roll (deg)
    min_separation_m_min: float | None = None  # a fleet's: the smallest gap between two robots

    def failures(self, measured: dict) -> list[str]:
        """Each expectation a run's figures (sim/loop/summary.py's `figures`) do not meet, with the measured value."""
        out = []
        for name in ("reached_goal", "collision"):
            wanted = getattr(self, name)
            if wanted is not None and measured[name] != wanted:
                out.append(f"{name} is {str(measured[name]).lower()}, expected {str(wanted).lower()}")
        for f in dataclasses.fields(self):
            if f.name.endswith(("_max", "_min")) and getattr(self, f.name) is not None:
                quantity, limit, is_max = f.name[:-4], getattr(self, f.name), f.name.endswith("_max")
                value = measured[quantity]
                if value is None or (value > limit if is_max else value < limit):
                    shown = "not measured" if value is None else f"{value:.6g}"
                    out.append(f"{quantity} {shown} {'>' if is_max else '<'} {f.name[-3:]} {limit:g}")
        return out


# Coordination of several robots ([fleet] coordination): "prioritized", each robot planning in turn round the
# space-time paths of those before it and yielding to them; "replan", each treating the others, as the camera sees
# them, as moving obstacles and replanning. Either way a tie goes to the robot listed first (sim/loop/fleet.py).
COORDINATIONS = ("prioritized", "replan")


@dataclass(frozen=True, kw_only=True)
class FleetConfig:
    """How several robots under one camera keep out of one another's way ([fleet])."""

    coordination: Literal["prioritized", "replan"] = "prioritized"

    def __post_init__(self) -> None:
        check_bounds(self)


def robot_prefix(index: int, name: str) -> str:
    """The prefix of a fleet robot's names in the MJCF model: none for the first (the scene's own robot)."""
    return "" if index == 0 else f"{name}/"


@dataclass(frozen=True, kw_only=True)
class FleetRobot:
    """One robot of a fleet ([[robots]]): its name, its tag, its start and goal, and the planner and controller
    `kind` it has in place of the scenario's (None: the scenario's)."""

    name: str
    tag_id: int
    start: Pose
    goal: Pose
    goal_tolerance_m: float = GOAL_TOLERANCE_M
    goal_tolerance_deg: float = GOAL_TOLERANCE_DEG
    planner_kind: str | None = None
    controller_kind: str | None = None


@dataclass(frozen=True)
class Member:
    """One robot of a run as the run's outputs name it: its name (None: a robot alone), start, goal and tag id."""

    name: str | None
    start: Pose
    goal: Pose
    tag_id: int


@dataclass(frozen=True, kw_only=True)
class Scenario:
    name: str
    source: str  # the file it came from, for messages
    arena_size: tuple[float, float]
    start: Pose
    goal: Pose
    obstacles: tuple[Obstacle, ...]
    goal_tolerance_m: float = GOAL_TOLERANCE_M
    goal_tolerance_deg: float = GOAL_TOLERANCE_DEG
    robot: RobotConfig = field(default_factory=RobotConfig)
    motors: MotorConfig = field(default_factory=MotorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    wheel_control: WheelControlConfig = field(default_factory=WheelControlConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    tuio: TuioConfig = field(default_factory=TuioConfig)
    ros2: Ros2Config = field(default_factory=Ros2Config)
    expect: Expectations = field(default_factory=Expectations)
    # Several robots under the camera ([[robots]]; start and goal are then the first's); () for one robot.
    robots: tuple[FleetRobot, ...] = ()
    fleet: FleetConfig = field(default_factory=FleetConfig)

    @property
    def world(self) -> World:
        """The part of the scenario the MjSpec build reads."""
        return World(
            arena_size=self.arena_size,
            obstacles=self.obstacles,
            start=self.start,
            motors=self.motors,
            sim=self.sim,
            camera=self.camera,
            # The first robot is the scene's own: it wears its table's tag (a scenario made in code may not say so).
            robot=self.robot if not self.robots else dataclasses.replace(self.robot, tag_id=self.robots[0].tag_id),
            others=tuple(
                Placement(prefix=robot_prefix(i, r.name), start=r.start, tag_id=r.tag_id)
                for i, r in enumerate(self.robots)
                if i > 0
            ),
        )

    @property
    def members(self) -> tuple[Member, ...]:
        """Each robot of a run as its outputs name it, in the scenario's order: a robot alone (name None), or each
        of [[robots]]."""
        if not self.robots:
            return (Member(name=None, start=self.start, goal=self.goal, tag_id=self.robot.tag.id),)
        return tuple(Member(name=r.name, start=r.start, goal=r.goal, tag_id=r.tag_id) for r in self.robots)

    @property
    def is_fleet(self) -> bool:
        """Whether the scenario has [[robots]]: several robots (or one) under one camera, each by its name."""
        return bool(self.robots)

    def lane(self, index: int) -> "Scenario":
        """The scenario as robot `index` of the fleet sees it alone: its start, goal, tag and kinds in the
        scenario's place (the others are added by the fleet's loop as it runs)."""
        r = self.robots[index]
        return dataclasses.replace(
            self,
            start=r.start,
            goal=r.goal,
            goal_tolerance_m=r.goal_tolerance_m,
            goal_tolerance_deg=r.goal_tolerance_deg,
            robot=dataclasses.replace(self.robot, tag_id=r.tag_id),
            planner=self.planner if r.planner_kind is None else dataclasses.replace(self.planner, kind=r.planner_kind),
            controller=self.controller
            if r.controller_kind is None
            else dataclasses.replace(self.controller, kind=r.controller_kind),
            robots=(),
        )

    @property
    def dynamic(self) -> bool:
        """Whether any obstacle moves or appears late."""
        return any(o.dynamic for o in self.obstacles)

    @property
    def replan(self) -> str:
        """`[planner] replan` as it applies: as written, else "never" where nothing moves and "on_change" otherwise."""
        if self.planner.replan is not None:
            return self.planner.replan
        return "on_change" if self.dynamic else "never"

    @property
    def base_dir(self) -> Path:
        """The folder of the scenario's file, where a `module:attr` plug-in may live."""
        return Path(self.source).resolve().parent
