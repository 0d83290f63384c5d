"""A scenario as the testbed holds it: the world, every part's configuration, and what a suite expects of a run."""

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from planner import PlannerConfig
from sim.camera.config import CameraConfig
from sim.camera.detector import DetectorConfig
from sim.control.estimator import EstimatorConfig
from sim.control.odometry import OdometryConfig
from sim.control.samson import ControllerConfig
from sim.control.wheel_pi import WheelControlConfig
from sim.errors import BadInput
from sim.links.tuio import TuioConfig
from sim.world.config import MotorConfig, Obstacle, Pose, RobotConfig, SimConfig, World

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
    expect: Expectations = field(default_factory=Expectations)

    @property
    def world(self) -> World:
        """The part of the scenario the MjSpec build reads."""
        return World(
            arena_size=self.arena_size, obstacles=self.obstacles, start=self.start, robot=self.robot,
            motors=self.motors, sim=self.sim, camera=self.camera,
        )  # fmt: skip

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
