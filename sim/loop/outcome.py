"""What a closed-loop run measured, and where its wall time went."""

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np


@dataclass
class Timing:
    """Wall time (s) spent in each stage of the loop."""

    render_s: float = 0.0
    detect_s: float = 0.0
    physics_s: float = 0.0
    control_s: float = 0.0
    log_s: float = 0.0
    rosbag_s: float = 0.0  # writing the ROS 2 bag (--rosbag), on the loop's thread; 0 without one


class Status(StrEnum):
    """How a run ended (summary.json's `status`: these strings). A fleet's is its first robot's that did not reach its
    goal, or GOAL_REACHED."""

    GOAL_REACHED = "goal reached"
    COLLISION = "collision"  # the robot touched an obstacle (or, in a fleet, another robot)
    TIMEOUT = "timeout"  # the run's time ran out: the controller never finished, or the loop held the robot
    OFF_GOAL = "off goal"  # the controller finished outside the goal's tolerance
    NEVER_DECODED = "never decoded"  # the tag was never seen, so nothing moved
    CONTROLLER_FAILED = "controller failed"  # it raised, fell silent, or commanded what no wheel can do
    PLANNER_FAILED = "planner failed"  # a replan's planner raised or answered a path that must not be tracked
    HALTED = "halted"  # a fleet's robot whose run another's collision ended


class Hold(StrEnum):
    """Why the loop holds a robot at rest."""

    SAFETY = "safety"  # the safety layer: an obstacle predicted within reach before the robot could brake
    NO_PATH = "no path"  # the planner found none in the world as known
    DONE = "done"  # a fleet's robot whose run has ended, at rest while the others go on


@dataclass
class Outcome:
    """What a closed-loop run measured, against MuJoCo's ground truth.

    status: how it ended (Status); `failure` says why where a controller or a planner failed, or a hold timed out.
    """

    status: Status
    failure: str | None  # what ended it: a controller that failed ("controller failed"), or a hold ("timeout")
    planner: str  # its `kind`, or the class of the object passed in
    controller: str
    reached_goal: bool
    collision: bool
    sim_time_s: float
    wall_time_s: float
    steps: int
    final_pose: np.ndarray
    frames: int
    detected: int
    windows: int  # frames the decoder read as a window (area-of-interest readout)
    times: np.ndarray  # (n,) sim time of each control step (s)
    true_poses: np.ndarray  # (n, 3) MuJoCo's pose at each control step
    estimates: np.ndarray  # (n, 3) the estimate the controller was given (NaN before the first decode)
    cross_track: np.ndarray  # (k,) true cross-track error (m) at the control steps while translating
    estimate_errors: np.ndarray  # (m, 2) position (m) and heading (rad) error of each decoded frame
    # (steps, 2) the (left, right) motor voltages of each physics step: the run's physics, to replay bare
    voltages: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    timing: Timing = field(default_factory=Timing)
    last_frame: np.ndarray | None = None  # the last full frame recorded (RGB); None for a run with no recording
    calibration: dict = field(default_factory=lambda: {"source": "truth", "reprojection_rms_px": None})
    replans: int = 0  # plans made after the first (a world that moves), those that found no path included
    replan_times: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (replans,) wall seconds each took
    safety_stops: int = 0  # times the robot was held: a predicted obstacle, or no path
    min_clearance: float = (
        math.inf
    )  # smallest true gap (m) between footprint and obstacle, in the plane; < 0 on contact
    max_tilt_deg: float = 0.0  # the body's largest tilt from upright (deg) over every physics step: pitch and roll
    control: dict | None = None  # an external controller's link: what it carried (sim/links/external.py)
    ros2: dict | None = None  # the live ROS 2 node's counts (sim/outputs/ros2.py), set by sim.run; None without one

    @property
    def robot_outcomes(self) -> tuple["Outcome", ...]:
        """Each robot's outcome, in the scenario's order: this one's alone (a FleetOutcome has one a robot)."""
        return (self,)

    @property
    def driven(self) -> np.ndarray:
        """(n, 2) true axle-centre positions at each control step."""
        return self.true_poses[:, :2]


@dataclass
class FleetOutcome:
    """What a fleet's run measured: each robot's Outcome (by name, in the fleet's order), and the fleet's own."""

    robots: dict[str, Outcome]
    status: Status  # GOAL_REACHED (every robot), COLLISION (any contact), or the first robot's status otherwise
    min_separation: float  # smallest true gap (m) between two robots' footprints; negative on contact
    makespan_s: float | None  # sim time when the last robot was done on its goal; None unless every one reached it
    sim_time_s: float
    wall_time_s: float
    timing: Timing
    last_frame: np.ndarray | None
    ros2: dict | None = None  # the live ROS 2 node's counts, as Outcome's

    @property
    def reached_goal(self) -> bool:
        return all(o.reached_goal for o in self.robots.values())

    @property
    def collision(self) -> bool:
        return any(o.collision for o in self.robots.values())

    @property
    def robot_outcomes(self) -> tuple[Outcome, ...]:
        """Each robot's outcome, in the fleet's order."""
        return tuple(self.robots.values())
