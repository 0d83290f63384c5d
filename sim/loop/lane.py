"""One robot's loop: its planner and controller, its estimator, encoders and wheel PIs, its plan, its frames and its
decoder's window, its guard (replanning and the safety layer), and what its run measured.

A lane does not step the physics: sim/loop/stepper.py's Stepper does, for one lane (Simulation) or many (Fleet),
calling each lane's phases of a physics step in turn: `before_step(k)` (frames due, and at a control period's start
the controller), `drive_wheels()`, `after_step()` (whether it touched an obstacle), and `end_period()`.
"""

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from planner.geometry import wrap_angle
from planner.problem import NoPathError
from planner.pso_planner import Plan
from sim.camera.optics import Optics
from sim.camera.render import OverheadCamera
from sim.control.estimator import ESTIMATORS, ResetEstimator
from sim.control.odometry import Encoders
from sim.control.path import PathGeometry, path_errors, path_geometry
from sim.control.plugins import (
    Controller,
    FrameSink,
    Planner,
    PluginError,
    PluginFailed,
    check_interface,
    failed,
    make_controller,
    make_planner,
    plugin_name,
)
from sim.control.wheel_pi import WheelSpeedPI
from sim.links.external import ControllerSilent, ExternalController
from sim.loop.capture import CameraChain
from sim.loop.clearance import Clearance
from sim.loop.decoder import decoder_camera
from sim.loop.frames import LaneFrames
from sim.loop.guard import HOLD_REASONS, STOPPED_SPEED, STOPPED_YAW, Guard
from sim.loop.outcome import Outcome, Status, Timing
from sim.loop.planning import has_path, inflation, make_plan, problem_for, run_timeout
from sim.loop.replanning import MovingWorld, Others
from sim.loop.transport import InlineCapture, open_capture
from sim.outputs.log import Log, NullLog
from sim.scenario.model import Scenario
from sim.scenario.validate import check_world
from sim.world.build import TOUCH_SENSOR, touch_sensors
from sim.world.config import Pose
from sim.world.kinematics import wheel_speeds
from sim.world.motor import motor_params
from sim.world.robot import RobotIds, RobotParams, resolve_ids
from sim.world.state import true_pose, true_velocity

# Cross-track is scored while the robot translates faster than this (m/s): turning in place is not tracking.
TRACKING_SPEED = 0.005
# Wheel-speed setpoints keep this margin below the no-load speed at the supply voltage.
WHEEL_SPEED_MARGIN = 0.8
# The motors go to the log in blocks of at least this many physics steps (one second at the default 2 ms): one
# call a step cost the loop a third of what the physics did.
MOTOR_BLOCK_STEPS = 500


@dataclass(frozen=True)
class Seat:
    """Where a lane sits in the world it steps with: the world's model and state, the robot's body, and, in a fleet
    (sim/loop/fleet.py), its place (index, its names' prefix in the model), the others as it knows them at a sim
    time, whether it records the camera's full frames, and the renderer the fleet's captures share."""

    model: mujoco.MjModel
    data: mujoco.MjData
    robot: RobotParams
    index: int = 0
    prefix: str = ""
    others: Callable[[float], Others] | None = None  # None: a robot alone
    records_frames: bool = True
    others_prefixes: tuple[str, ...] = ()  # the other robots' names' prefixes in the model
    renderer: OverheadCamera | None = None


@dataclass
class LaneState:
    """What changes over one run of a lane."""

    status: Status | None = None
    failure: str | None = None  # what ended a run whose controller or planner failed, or a hold that timed out
    clamped: int = 0  # wheel commands past the motors' reach, scaled down
    setpoints: tuple[float, float] = (0.0, 0.0)
    step: int = 0  # physics steps taken
    path_hint: int = 0
    closed: bool = False
    times: list = field(default_factory=list)
    true_poses: list = field(default_factory=list)
    estimates: list = field(default_factory=list)
    cross_track: list = field(default_factory=list)
    voltages: list = field(default_factory=list)
    timing: Timing = field(default_factory=Timing)
    # The motors since the last block logged, as each physics step was driven, for the log: (sim time, left and right
    # speed, left and right setpoint) rows, and the armature currents after each step where MuJoCo has them.
    wheels: list = field(default_factory=list)
    currents: list = field(default_factory=list)
    least_upright: float = 1.0  # the smallest cosine of the body's tilt yet (its z axis against the world's)


class Lane:
    """One robot's loop on a world it may share: reset(seed) plans its run; the stepper calls its phases."""

    def __init__(
        self,
        scenario: Scenario,
        seat: Seat,
        *,
        planner: Planner | None = None,
        controller: Controller | None = None,
        log: Log | None = None,
        frame_sinks: Sequence[FrameSink] = (),
        inline_capture: bool = False,
    ) -> None:
        """scenario: the robot's own (a fleet's Scenario.lane); planner, controller: objects in place of the
        scenario's `kind`s; log: the run's recording; frame_sinks: observers of each frame as it reaches the
        estimator; inline_capture: every frame captured on this thread (a fleet's lanes always are)."""
        self.scenario, self.seat = scenario, seat
        self.model, self.data, self.robot = seat.model, seat.data, seat.robot
        self.alone = seat.others is None
        self.ids: RobotIds = resolve_ids(self.model, seat.prefix)
        # A fleet's robots after the first draw their own streams of the seed (the camera's dropout is the camera's,
        # so it is drawn alike for all); the first draws the seed's as a robot alone does.
        self.stream: tuple[int, ...] = () if seat.index == 0 else (1000 + seat.index,)
        self.records_frames = seat.records_frames
        check_world(scenario, self.model, self.robot)
        self.planner_name = plugin_name(planner, scenario.planner.kind)
        self.controller_name = plugin_name(controller, scenario.controller.kind)
        self.planner = planner or make_planner(scenario.planner, scenario.base_dir)
        self.controller = controller or make_controller(scenario.controller, scenario.base_dir)
        # Objects passed in are held to the protocols as a scenario's `module:attr` is when it loads.
        if planner is not None and not callable(getattr(planner, "solve", None)):
            check_interface(planner, self.planner_name, "planner")
        if controller is not None:
            check_interface(controller, self.controller_name, "controller")
        self.log = log or NullLog()
        self.recording = type(self.log) is not NullLog
        # Whether the log takes the frames recorded whole (the recording and the bag do; a live node may not).
        self.frames_logged = self.recording and bool(getattr(self.log, "frames_logged", True))
        # Whether the log takes the motors at every physics step (the recording does; the ROS 2 bag does not).
        self.log_motors = self.recording and bool(getattr(self.log, "motors_logged", True))
        # And whether it takes the truth, the command and the wheels at each control step (the bag does).
        self.log_control = self.recording and bool(getattr(self.log, "control_logged", True))
        self.frame_sinks = tuple(frame_sinks)
        # The camera as the API and the scoring see it (it renders only when asked); the loop's frames are rendered
        # and decoded by a capture of their own, inline or in a process beside the physics (sim/loop/transport.py).
        self.camera = OverheadCamera(self.model, self.data, scenario.camera)
        inline = inline_capture or not self.alone
        # A process of its own starts now, while the board is calibrated.
        self.capture = InlineCapture() if inline else open_capture(scenario.camera)
        self.capture_inline = isinstance(self.capture, InlineCapture)
        try:
            self.decoder_camera = decoder_camera(scenario.world, self.camera.truth)
            chain = CameraChain(
                camera=scenario.camera,
                tag=scenario.robot.tag,
                detector=scenario.detector,
                decoder=self.decoder_camera,
                others=seat.others_prefixes,
            )
            shared = () if seat.renderer is None else (seat.renderer,)  # a fleet's lanes capture through one renderer
            self.capture.setup(self.model, scenario.world, chain, self.robot, self.ids.qpos_root, *shared)
        except BaseException:
            self.capture.close()
            raise
        self.optics_ideal = Optics(scenario.camera).ideal and scenario.camera.noise_std == 0
        self.motors = [motor_params(self.model, a) for a in self.ids.motors]
        acts = self.ids.motor_act
        self.motor_acts = None if None in acts else acts  # the motors' current states, where they have them
        self.max_wheel_speed = WHEEL_SPEED_MARGIN * min(m.no_load_speed(m.supply_voltage) for m in self.motors)
        fixed = any(not o.dynamic for o in scenario.obstacles)
        self.touch_sensor = int(self.model.sensor(seat.prefix + TOUCH_SENSOR).adr[0]) if fixed else None
        # A world that moves: replans and the safety layer at each control step (sim/loop/replanning.py), each touch
        # sensor read. None where nothing moves: the loop is as it was. A fleet's robot always has one: the others
        # move.
        clearance = inflation(self.robot, scenario.planner)
        self.moving = (
            MovingWorld(scenario, self.robot, clearance, seat.others) if scenario.dynamic or not self.alone else None
        )
        self.touch_sensors = touch_sensors(self.model, seat.prefix)
        self.replan_mode = scenario.replan if self.alone else scenario.planner.replan or "on_change"
        # The smallest clearance the robot keeps (min_clearance_m), and the obstacles as it measures them.
        self.clearance = Clearance(scenario.obstacles, self.robot.footprint, self.robot.circumscribed_radius)
        self.obstacle_radii, self.mover_rows = self.clearance.radii, self.clearance.mover_rows
        self.timestep = self.model.opt.timestep
        # What every physics step reads and writes, looked up once (MjData's views are made anew on each access).
        self._sensors, self._ctrl = self.data.sensordata, self.data.ctrl
        # A controller that commands the wheels themselves (an external one: rad/s, left and right), not (v, omega).
        self.wheel_commands = bool(getattr(self.controller, "wheel_commands", False))
        self.frames = LaneFrames(self)
        self.guard = Guard(self)
        # Each run's own parts, made by reset(seed).
        self.plan: Plan | None = None
        self.path: np.ndarray | None = None  # the path in force: the plan's, then each replan's
        self.encoders: Encoders | None = None
        self.estimator: ResetEstimator | None = None  # or the FusedEstimator that extends it
        self.wheel_loops: list[WheelSpeedPI] = []
        self.scoring_path: PathGeometry | None = None
        self.timeout = math.inf
        self.state: LaneState | None = None
        self.pending_goal: Pose | None = None  # a new goal (set_goal), taken at the next control step
        self.goals = self.goals_refused = 0

    def reset(self, seed: int = 0) -> Plan:
        """Plan from this seed and put the robot's loop on its start (the world is reset by its stepper); raises
        NoPathError or InvalidPathError."""
        s, key = self.scenario, self.stream
        problem = problem_for(s, self.robot)
        if self.moving is not None:  # planned around the world as known at the start, each mover swept ahead
            self.moving.forget()
            problem = self.moving.problem(0.0, problem.start)
        try:
            self.plan = make_plan(
                self.planner,
                problem,
                np.random.default_rng([seed, *key] if key else seed),
                s.planner.spacing_m,
                self.planner_name,
            )
        except NoPathError:
            # In a world that moves, no path now is no path yet: the robot holds on its start and plans again, as it
            # does for a replan that finds none (a door shut for the run's first seconds).
            if self.moving is None or self.replan_mode == "never" or not has_path(problem_for(s, self.robot, True)):
                raise  # nothing that moves is in the way: waiting opens nothing
            self.plan = Plan.of_path(problem, problem.start_xy[None].copy(), 0.0)
        self.replan_rng = np.random.default_rng([seed, 3, *key])
        self.frames.settle_all()  # a run stopped early leaves no frame behind in the capture
        self.capture.reset(seed, key)
        self.frames.reset(seed)
        self.encoders = Encoders(s.odometry, self.robot.wheel_radius, self.robot.half_track)
        estimator = ESTIMATORS[s.estimator.kind]
        self.estimator = estimator(s.estimator, self.encoders.wheel_radius, self.encoders.half_track)
        self.estimator.reset(0.0, self.encoder_angles())
        self.wheel_loops = [WheelSpeedPI(s.wheel_control, m) for m in self.motors]  # (left, right)
        self.scoring_path = path_geometry(self.plan.path)
        try:
            self.controller.reset(self.plan.path.copy(), np.array([s.goal.x, s.goal.y, s.goal.theta]))
        except ControllerSilent:
            raise
        except (Exception, SystemExit) as error:  # a user's controller may raise anything, exit included
            raise failed("controller", self.controller_name, error) from None
        if not hasattr(self.controller, "done"):
            raise PluginError(f"{self.controller_name!r} is not a controller: it has no `done` after reset()")
        self.timeout = run_timeout(s.sim, s.controller, self.plan.length)
        self.state = LaneState()
        self.clearance.reset()
        self.path = self.plan.path
        self.guard.reset(problem)
        return self.plan

    # The phases of a physics step, as the stepper calls them.

    @property
    def running(self) -> bool:
        """Whether the robot's run goes on (reset, and no status yet)."""
        return self.state is not None and self.state.status is None

    def before_step(self, k: int) -> bool:
        """What comes before the k-th physics step of a control period: frames and poses due, and at the period's
        start (for a run that goes on) the controller; whether the run goes on."""
        self.frames.arrivals()
        st = self.state
        if k != 0 or st.status is not None:
            return st.status is None
        self.frames.deliver()
        try:
            self.control()
        except (PluginFailed, ControllerSilent) as error:  # the run ends, and says so in its summary
            self.end(Status.CONTROLLER_FAILED, str(error))
            return False
        if st.status is not None:  # a replan that failed
            return False
        if self.controller.done and self.stopped() and self.guard.hold is None:
            st.status = self.judge()
            return False
        return True

    def drive_wheels(self) -> None:
        """Before a physics step: the wheel PIs from the wheels' speeds to the motors' voltages."""
        t0 = time.perf_counter()
        st = self.state
        (motor_left, motor_right), (speed_left, speed_right) = self.ids.motors, self.ids.wheel_speeds
        sensors, dt, (pi_left, pi_right), (set_left, set_right) = (
            self._sensors,
            self.timestep,
            self.wheel_loops,
            st.setpoints,
        )
        left, right = sensors.item(speed_left), sensors.item(speed_right)
        volts_left, volts_right = pi_left.step(set_left, left, dt), pi_right.step(set_right, right, dt)
        ctrl = self._ctrl
        ctrl[motor_left], ctrl[motor_right] = volts_left, volts_right
        st.voltages.append((volts_left, volts_right))
        if self.log_motors:
            st.wheels.append((self.data.time, left, right, *st.setpoints))
        st.timing.control_s += time.perf_counter() - t0

    def after_step(self) -> bool:
        """After a physics step: the motors logged (as they were driven into it); whether a robot geom touched an
        obstacle."""
        st, sensors = self.state, self._sensors
        st.least_upright = min(st.least_upright, self.data.xmat.item(self.ids.chassis, 8))  # the body's z, up's share
        if self.moving is None:
            touching = self.touch_sensor is not None and sensors.item(self.touch_sensor) > 0
        else:  # the fixed obstacles' sensor and each mover's
            touching = any(sensors.item(address) > 0 for address in self.touch_sensors)
        if self.log_motors and self.motor_acts is not None:  # the currents as the step left them, for the log
            act = self.data.act
            st.currents.append((act.item(self.motor_acts[0]), act.item(self.motor_acts[1])))
        st.step += 1
        return touching

    def end_period(self) -> None:
        """A control period's end: the poses due delivered; the run timed out if it has gone on too long."""
        st = self.state
        self.frames.deliver()
        if len(st.wheels) >= MOTOR_BLOCK_STEPS:
            self.log_motors_block()
        if st.status is None and self.data.time > self.timeout:
            self.frames.settle_all()
            st.status = Status.TIMEOUT if self.frames.detected else Status.NEVER_DECODED
            if self.guard.hold is not None:  # not the controller's doing: the loop held the robot, and says why
                st.failure = f"held since {self.guard.state.held_since:.2f} s sim: {HOLD_REASONS[self.guard.hold]}"

    def log_motors_block(self) -> None:
        """The motors at each physics step since the last block to the log, at once: their voltages, currents
        (MuJoCo's state with inductance, eq. 11, else eq. 12's (V - K_t phi_dot) / R_a), speeds and setpoints."""
        st = self.state
        t0 = time.perf_counter()
        n = len(st.wheels)
        rows = np.fromiter(itertools.chain.from_iterable(st.wheels), float, 5 * n).reshape(n, 5)
        volts = np.fromiter(itertools.chain.from_iterable(st.voltages[-n:]), float, 2 * n).reshape(n, 2)
        speeds = rows[:, 1:3]
        if self.motor_acts is not None:
            currents = np.array(st.currents)
        else:
            constants = np.array([[m.torque_constant for m in self.motors]])
            currents = (volts - constants * speeds) / np.array([[m.resistance for m in self.motors]])
        self.log.motors(np.arange(st.step - n, st.step), rows[:, 0], volts, currents, speeds, rows[:, 3:5])
        st.wheels, st.currents = [], []
        st.timing.log_s += time.perf_counter() - t0

    def collided(self) -> None:
        """The run ends on a touch: the smallest gap is at most zero."""
        st = self.state
        st.status = Status.COLLISION
        self.clearance.touched(true_pose(self.data, self.ids), self.data.mocap_pos)

    def end(self, status: Status, failure: str | None = None) -> None:
        """The run ends with this status, and why (a failure, or a fleet's halt)."""
        self.state.status, self.state.failure = status, failure

    def park(self) -> None:
        """A fleet's robot that is done stops where it is, its wheels held at rest, while the others go on."""
        self.state.setpoints = (0.0, 0.0)
        self.guard.park()

    # What the guard asks of its lane.

    def set_goal(self, goal: Pose) -> None:
        """A new goal for the run, from any thread (a ROS 2 node's /goal_pose): at the next control step the robot
        replans to it from its estimate, and the run is judged against it."""
        self.pending_goal = goal

    def follow(self, path: np.ndarray, new_goal: bool = False) -> None:
        """A replan's path in force: scored from its start, handed to the controller (its `follow`, else reset; a new
        goal's, reset with it)."""
        s = self.scenario
        self.path = path
        self.scoring_path = path_geometry(path)
        self.state.path_hint = 0
        follow = getattr(self.controller, "follow", None)
        try:
            if callable(follow) and not new_goal:
                follow(path.copy())
            else:
                self.controller.reset(path.copy(), np.array([s.goal.x, s.goal.y, s.goal.theta]))
        except (Exception, SystemExit) as error:  # a user's controller may raise anything, exit included
            raise failed("controller", self.controller_name, error) from None

    def allow(self, t: float, length: float) -> None:
        """The run may last at least as long from sim time t as a path of this length needs."""
        s = self.scenario
        self.timeout = max(self.timeout, t + run_timeout(s.sim, s.controller, length))

    def commanded_speed(self) -> float:
        """The forward speed (m/s) the last wheel setpoints ask for."""
        left, right = self.state.setpoints
        return 0.5 * self.robot.wheel_radius * (left + right)

    # The control step.

    def control(self) -> None:
        """Dead-reckon the estimate, step the controller on it, score the true cross-track against the plan."""
        st, d = self.state, self.data
        t0 = time.perf_counter()
        logged = bagged = 0.0
        if self.log_control:  # the control step's sim time, first (/clock: a node in lockstep acts on it)
            self.log.tick(st.step, d.time)
            bagged = time.perf_counter() - t0
        estimate = self.estimator.odometry(d.time, self.encoder_angles())
        if estimate is not None and self.pending_goal is not None:
            goal, self.pending_goal = self.pending_goal, None
            self.guard.retarget(goal, estimate, d.time)
            if st.status is not None:
                return
        if estimate is not None:
            if self.moving is not None:
                self.guard.look(estimate, d.time)
            if st.status is not None:
                return
            # The estimate the controller is given goes out before it answers (/odom: a ROS 2 controller acts on it).
            t1 = time.perf_counter()
            self.log.fused(st.step, d.time, estimate, self.estimator.covariance, self.estimator.twist)
            logged = time.perf_counter() - t1
            # A held robot brakes no harder than its tyres and its caster carry; a fleet's robot also follows a command
            # that jumps no faster (a robot alone is planned for from where it stops instead: Guard.braking_rest).
            if self.guard.hold is not None:
                st.setpoints = self.guard.braked(st.setpoints)
            elif self.alone:
                st.setpoints = self.command(estimate, d.time)
            else:
                st.setpoints = self.guard.slewed(st.setpoints, self.command(estimate, d.time))
        truth = true_pose(d, self.ids)
        self.clearance.look(truth, self.data.mocap_pos)
        st.times.append(d.time)
        st.true_poses.append(truth)
        st.estimates.append(estimate if estimate is not None else np.full(3, np.nan))
        velocity = true_velocity(d, self.ids)
        if self.log_control:
            t1 = time.perf_counter()
            self.log_state(truth, velocity)
            bagged += time.perf_counter() - t1
            st.timing.rosbag_s += bagged
        if math.hypot(velocity[0], velocity[1]) > TRACKING_SPEED and self.scoring_path.length > 0:
            st.path_hint, _, e_y, e_theta, _ = path_errors(self.scoring_path, truth, st.path_hint)
            st.cross_track.append(e_y)
            t1 = time.perf_counter()
            self.log.errors_tracking(st.step, d.time, e_y, math.degrees(e_theta))
            logged += time.perf_counter() - t1
        # What went to the logs is logging's time (log_s); the bag's is its own (rosbag_s).
        st.timing.log_s += logged
        st.timing.control_s += time.perf_counter() - t0 - logged - bagged

    def log_state(self, truth: np.ndarray, velocity: np.ndarray) -> None:
        """What a control step hands the logs beside the estimate: the true pose and velocity, the wheels' command
        as (v, omega), and the wheels' angles, speeds and motor torques."""
        st, d, log, r = self.state, self.data, self.log, self.robot
        log.ground_truth(st.step, d.time, truth, velocity)
        left, right = st.setpoints
        log.command(
            st.step, d.time, 0.5 * r.wheel_radius * (left + right), r.wheel_radius * (right - left) / (2 * r.half_track)
        )
        speeds = tuple(self._sensors.item(address) for address in self.ids.wheel_speeds)
        torques = tuple(self.motors[wheel].torque_constant * self.current(wheel, speeds[wheel]) for wheel in range(2))
        log.wheels(st.step, d.time, tuple(d.qpos.item(address) for address in self.ids.wheel_qpos), speeds, torques)

    def command(self, estimate: np.ndarray, t: float) -> tuple[float, float]:
        """The controller's command for this period as (left, right) wheel setpoints (rad/s); PluginFailed, naming
        it, for a controller that raises or answers anything but two finite numbers within reach of the wheels."""
        name = self.controller_name
        try:
            command = self.controller.step(estimate.copy(), t)
        except (PluginFailed, ControllerSilent):
            raise
        except (Exception, SystemExit) as error:  # a user's controller may raise anything, exit included
            raise failed("controller", name, error) from None
        try:
            first, second = (float(value) for value in command)
        except (TypeError, ValueError):
            raise PluginFailed(f"controller {name!r} returned {_shown(command)}, not two numbers (v, omega)") from None
        if not (math.isfinite(first) and math.isfinite(second)):
            raise PluginFailed(f"controller {name!r} returned ({first}, {second}) at {t:.2f} s sim: not finite")
        if self.wheel_commands:
            setpoints = self.limit_wheels(first, second)
            if setpoints != (first, second):  # past what the motors can turn at the supply: scaled down, and counted
                self.state.clamped += 1
        else:
            setpoints = self.wheel_setpoints(first, second)
        if not all(math.isfinite(value) for value in setpoints):
            raise PluginFailed(f"controller {name!r} returned ({first:g}, {second:g}) at {t:.2f} s sim: no wheel speed")
        return setpoints

    # Reading the robot.

    def wheel_setpoints(self, v: float, omega: float) -> tuple[float, float]:
        """(left, right) wheel speeds for (v, omega), scaled down together to stay under the wheel limit."""
        return self.limit_wheels(*wheel_speeds(v, omega, self.robot.wheel_radius, self.robot.half_track))

    def limit_wheels(self, left: float, right: float) -> tuple[float, float]:
        """(left, right) wheel speeds (rad/s) scaled down together to stay under the wheel limit."""
        scale = max(abs(left), abs(right)) / self.max_wheel_speed
        if scale > 1.0:
            left, right = left / scale, right / scale
        return left, right

    def judge(self) -> Status:
        """The testbed's verdict on a controller that says it is done: stopped within the goal's tolerance?"""
        s, final = self.scenario, true_pose(self.data, self.ids)
        position = math.hypot(final[0] - s.goal.x, final[1] - s.goal.y)
        heading = abs(math.degrees(wrap_angle(final[2] - s.goal.theta)))
        return (
            Status.GOAL_REACHED
            if position <= s.goal_tolerance_m and heading <= s.goal_tolerance_deg
            else Status.OFF_GOAL
        )

    def encoder_angles(self) -> tuple[float, float]:
        """(left, right) wheel angles (rad) as the encoders count them."""
        left, right = self.ids.encoders
        return self.encoders.read((float(self.data.sensordata[left]), float(self.data.sensordata[right])))

    def stopped(self) -> bool:
        velocity = true_velocity(self.data, self.ids)
        return math.hypot(velocity[0], velocity[1]) < STOPPED_SPEED and abs(velocity[2]) < STOPPED_YAW

    def current(self, wheel: int, speed: float) -> float:
        """Armature current (A): MuJoCo's state with inductance (eq. 11), else eq. 12's (V - K_t phi_dot) / R_a."""
        act = self.ids.motor_act[wheel]
        if act is not None:
            return float(self.data.act[act])
        motor = self.motors[wheel]
        voltage = float(self.data.ctrl[self.ids.motors[wheel]])
        return (voltage - motor.torque_constant * speed) / motor.resistance

    # What the run measured.

    def result(self) -> Outcome:
        """What the run measured (its physics time and wall time are the stepper's); the first call also sends what
        the log still buffers."""
        st, frames, guard = self.state, self.frames, self.guard.state
        if not st.closed:
            if st.wheels:
                self.log_motors_block()
            t0 = time.perf_counter()
            frames.settle_all()  # frames still on their way are counted and recorded, as they were decoded
            self.log.send()  # the frames still encoding, and the last buffered seconds
            st.timing.log_s += time.perf_counter() - t0
            st.closed = True
        return Outcome(
            status=st.status or "interrupted",
            failure=st.failure,
            planner=self.planner_name,
            controller=self.controller_name,
            reached_goal=st.status is Status.GOAL_REACHED,
            collision=st.status is Status.COLLISION,
            sim_time_s=float(self.data.time),
            wall_time_s=0.0,
            steps=st.step,
            final_pose=true_pose(self.data, self.ids),
            frames=frames.frames,
            detected=frames.detected,
            windows=frames.windows,
            times=np.array(st.times),
            true_poses=np.array(st.true_poses).reshape(-1, 3),
            estimates=np.array(st.estimates).reshape(-1, 3),
            cross_track=np.array(st.cross_track),
            estimate_errors=np.array(frames.estimate_errors).reshape(-1, 2),
            voltages=np.array(st.voltages).reshape(-1, 2),
            timing=st.timing,
            last_frame=frames.last_frame,
            control={**self.controller.link_report(), "clamped": st.clamped}
            if isinstance(self.controller, ExternalController)
            else None,
            calibration={
                "source": self.decoder_camera.source,
                "reprojection_rms_px": self.decoder_camera.reprojection_rms_px,
            },
            replans=guard.replans,
            replan_times=np.array(guard.replan_times),
            safety_stops=guard.safety_stops,
            min_clearance=self.clearance.smallest,
            max_tilt_deg=math.degrees(math.acos(max(-1.0, min(1.0, st.least_upright)))),
        )

    def close(self) -> None:
        """Free the renderers' GL contexts and stop the capture's process, if it has one."""
        try:
            self.capture.close()
        finally:
            self.camera.close()


def _shown(value: object) -> str:
    """A value as a message shows it: its repr, cut short."""
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."
