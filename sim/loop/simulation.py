"""The closed loop as a stepping object: physics and the wheel PI at the model step, the controller at its rate,
camera frames at the camera rate, the decoded tag pose and wheel odometry in the estimate the controller sees.

`Simulation(scenario)` builds the world once; `reset(seed)` plans and starts a run; `step()` advances one
control period; `done` says the run has ended; `result()` gives what it measured. Ground truth is read only
for scoring and logging: the planner sees the problem, the controller sees the estimate.
"""

import bisect
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from planner.exact import exact_shortest_path
from planner.geometry import wrap_angle
from planner.problem import NoPathError
from planner.pso_planner import Plan
from sim.camera.detector import TagDetector
from sim.camera.noise import FrameDropout
from sim.camera.optics import Optics
from sim.camera.render import OverheadCamera
from sim.control.estimator import ESTIMATORS, ResetEstimator
from sim.control.frame_velocity import PoseTracker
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
from sim.control.samson import BRAKE_FACTOR, FOLLOW_TURN_DEG, ControllerConfig
from sim.control.wheel_pi import WheelSpeedPI
from sim.links.external import ControllerSilent, ExternalController
from sim.loop.capture import CameraChain, FrameJob, FrameResult
from sim.loop.decoder import decoder_camera
from sim.loop.outcome import Hold, Outcome, Status, Timing
from sim.loop.planning import InvalidPathError, inflation, make_plan, problem_for, replan
from sim.loop.replanning import (
    CHECK_PERIOD_S,
    MIN_REPLAN_INTERVAL_S,
    NO_REPLAN_M,
    SAFETY_DECELERATION,
    SAFETY_PERIOD_S,
    MovingWorld,
    Others,
    footprint_clearance,
    look_s,
)
from sim.loop.transport import InlineCapture, Ticket, open_capture
from sim.outputs.log import Event, Log, NullLog
from sim.scenario.model import Scenario, ScenarioError
from sim.scenario.validate import check_world
from sim.world.build import TOUCH_SENSOR, build_model, touch_sensors
from sim.world.config import SimConfig
from sim.world.kinematics import body_velocity, wheel_speeds
from sim.world.motion import there as mocap_there
from sim.world.motor import motor_params
from sim.world.robot import RobotIds, RobotParams, resolve_ids, robot_params
from sim.world.state import true_pose, true_velocity

# Stopped means slower than this at the axle centre (m/s) and in yaw (rad/s).
STOPPED_SPEED, STOPPED_YAW = 0.002, 0.01
# Cross-track is scored while the robot translates faster than this (m/s): turning in place is not tracking.
TRACKING_SPEED = 0.005
# Motion blur: renders over an exposure are spaced so that the tag moves at most this far (px) between two.
BLUR_STEP_PX, MAX_EXPOSURE_RENDERS = 0.5, 8
# A fleet's robot follows a command that jumps (a replan that turns it on the spot, a hold's end) at this many times
# the controller's acceleration and turn acceleration, and no faster; held, it brakes at SAFETY_DECELERATION.
# Measured on `crossing` and `four_cross` under every imperfection: at 2x (1.2 m/s^2 by default) the robot pitches
# under 1 deg; at 2.5x 6.6 deg, at 3x 13.5 deg (the caster lifts); at once 27 deg, the deck striking the floor and the
# tilted plate read 4 cm off, so the filter rejects the camera for seconds. A robot alone is not slewed (this cost
# `crossing` 3.5 -> 13 mm of cross-track and `patrol` seed 4 a contact): held, it brakes at SAFETY_DECELERATION too,
# and a replan that would turn it round plans from where it comes to rest braking along its path (_braking_rest).
SLEW_FACTOR = 2.0
# Why the loop holds a robot, as a run that ends held says it.
HOLD_REASONS = {
    Hold.SAFETY: "the safety layer stopped it for an obstacle predicted in its way, and no replan found a way round",
    Hold.NO_PATH: "no path to the goal in the world as known (planning again every replan period)",
}
# A robot braking to a stop before it turns onto its new path is not replanned until it should have stopped and this
# much more (s): the controller's stop on the path in force and the plan from its end belong together.
BRAKING_GRACE_S = 0.1
# Wheel-speed setpoints keep this margin below the no-load speed at the supply voltage.
WHEEL_SPEED_MARGIN = 0.8


def is_touching(sensors: np.ndarray, address: int | None) -> bool:
    """Whether the robot touches an obstacle: its contact sensor's count at `address` in sensordata (None: a world
    without obstacles)."""
    return address is not None and sensors.item(address) > 0


def control_steps(rate_hz: float, timestep: float) -> int:
    """Physics steps per control period; the scenario's validation has made it a whole number."""
    return max(1, round(1.0 / (rate_hz * timestep)))


# However slow the controller is set to cruise, the run allows this many times the path's length at that speed.
CRUISE_TIME_FACTOR = 2.0


def run_timeout(sim: SimConfig, controller: ControllerConfig, length: float) -> float:
    """Sim seconds the run may take: the base, and per metre of path the configured share or, for a controller set
    to cruise slowly, twice the time at its cruise speed, whichever is longer."""
    per_m = max(sim.timeout_per_m_s, CRUISE_TIME_FACTOR / controller.cruise_speed)
    return sim.timeout_base_s + per_m * length


@dataclass(frozen=True)
class Lane:
    """What one robot of a fleet shares with the others (sim/loop/fleet.py makes it): the world's model and state,
    the robot's body, its place in the fleet (its index, its names' prefix in the model), the others as it knows
    them at a sim time, and whether it is the lane that records the camera's full frames."""

    model: mujoco.MjModel
    data: mujoco.MjData
    robot: RobotParams
    index: int
    prefix: str
    others: Callable[[float], Others]
    records_frames: bool
    others_prefixes: tuple[str, ...] = ()  # the other robots' names' prefixes in the model
    renderer: OverheadCamera | None = None  # the camera's renderer the fleet's captures share


class Simulation:
    """One scenario's world, run after run: reset(seed), then step() until done, then result().

    In a fleet (sim/loop/fleet.py), one robot's lane of the loop: the fleet steps the shared physics and calls each
    lane's phases of a step in turn."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        planner: Planner | None = None,
        controller: Controller | None = None,
        log: Log | None = None,
        frame_sinks: Sequence[FrameSink] = (),
        realtime: bool = False,
        inline_capture: bool = False,
        lane: Lane | None = None,
    ) -> None:
        """planner, controller: objects in place of the scenario's `kind`s; log: the run's recording (the caller opens
        and closes it); frame_sinks: observers of each frame as it reaches the estimator (the TUIO stream, an
        external controller); realtime: paced by the wall clock; inline_capture: every frame captured on this
        thread even where the camera's latency would put it in a process of its own (the same numbers: one core);
        lane: this is one robot of a fleet (`scenario` is its Scenario.lane), its frames captured inline."""
        if scenario.is_fleet and lane is None:
            raise ScenarioError(
                f"{scenario.source}: robots: a scenario with [[robots]] runs as a fleet: sim.Fleet, or sim.run"
            )
        self.scenario = scenario
        self.lane = lane
        if lane is None:
            self.model = build_model(scenario.world)
            self.data = mujoco.MjData(self.model)
            mujoco.mj_forward(self.model, self.data)
            self.ids: RobotIds = resolve_ids(self.model)
            self.robot = robot_params(self.model)
        else:
            self.model, self.data, self.robot = lane.model, lane.data, lane.robot
            self.ids = resolve_ids(self.model, lane.prefix)
        # A fleet's robots after the first draw their own streams of the seed (the camera's dropout is the camera's,
        # so it is drawn alike for all); the first draws the seed's as a robot alone does.
        self.stream: tuple[int, ...] = () if lane is None or lane.index == 0 else (1000 + lane.index,)
        # Whether this loop's frames are recorded whole (a fleet's first lane records the camera for all).
        self.records_frames = lane is None or lane.records_frames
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
        # Whether the log takes the motors at every physics step (the recording does; the ROS 2 bag does not).
        self.log_motors = self.recording and bool(getattr(self.log, "motors_logged", True))
        # And whether it takes the truth, the command and the wheels at each control step (the bag does).
        self.log_control = self.recording and bool(getattr(self.log, "control_logged", True))
        self.frame_sinks = tuple(frame_sinks)
        self.realtime = realtime
        # The camera as the API and the scoring see it (it renders only when asked); the loop's frames are rendered
        # and decoded by a capture of their own, inline or in a process beside the physics (sim/loop/transport.py).
        self.camera = OverheadCamera(self.model, self.data, scenario.camera)
        self.pinhole = self.camera.truth  # for scoring, the recording and the figure; never for decoding
        self.plate_m_to_px = self.pinhole.pixels_per_m(self.robot.plate_height)
        # How far the plate's corners are from the axle centre: a turn moves them by this times the angle.
        self.tag_reach_m = scenario.robot.tag.plate_side_m / math.sqrt(2)
        # A process of its own starts now, while the board is calibrated.
        self.capture = InlineCapture() if inline_capture or lane is not None else open_capture(scenario.camera)
        try:
            self.decoder_camera = decoder_camera(scenario.world, self.pinhole)
            chain = CameraChain(
                camera=scenario.camera,
                tag=scenario.robot.tag,
                detector=scenario.detector,
                decoder=self.decoder_camera,
                others=() if lane is None else lane.others_prefixes,
            )
            if lane is None:
                self.capture.setup(self.model, scenario.world, chain, self.robot, self.ids.qpos_root)
            else:  # a fleet's lanes capture inline, all through one renderer
                self.capture.setup(self.model, scenario.world, chain, self.robot, self.ids.qpos_root, lane.renderer)
        except BaseException:
            self.capture.close()
            raise
        self.optics_ideal = Optics(scenario.camera).ideal and scenario.camera.noise_std == 0
        self.motors = [motor_params(self.model, a) for a in self.ids.motors]
        self.max_wheel_speed = WHEEL_SPEED_MARGIN * min(m.no_load_speed(m.supply_voltage) for m in self.motors)
        fixed = any(not o.dynamic for o in scenario.obstacles)
        prefix = "" if lane is None else lane.prefix
        self.touch_sensor = int(self.model.sensor(prefix + TOUCH_SENSOR).adr[0]) if fixed else None
        # A world that moves: its mocap bodies set every physics step, each touch sensor read, replans and the safety
        # layer at each control step (sim/loop/replanning.py). None where nothing moves: the loop is as it was. A
        # fleet's robot always has one: the others move.
        clearance = inflation(self.robot, scenario.planner)
        self.moving = (
            MovingWorld(scenario, self.robot, clearance, None if lane is None else lane.others)
            if scenario.dynamic or lane is not None
            else None
        )
        self.touch_sensors = touch_sensors(self.model, prefix)
        self.replan_mode = scenario.replan if lane is None else scenario.planner.replan or "on_change"
        # The obstacles' true centres (n, 2) and radii, for the smallest clearance the robot keeps (min_clearance_m).
        self.obstacle_centres = np.array([[o.x, o.y] for o in scenario.obstacles], dtype=float).reshape(-1, 2)
        self.obstacle_radii = np.array([o.radius for o in scenario.obstacles], dtype=float)
        self.mover_rows = np.flatnonzero([o.dynamic for o in scenario.obstacles])
        self.control_every = control_steps(scenario.controller.rate_hz, self.model.opt.timestep)
        self.timestep = self.model.opt.timestep
        # What every physics step reads and writes, looked up once (MjData's views are made anew on each access).
        self._sensors, self._ctrl = self.data.sensordata, self.data.ctrl
        # A controller that commands the wheels themselves (an external one: rad/s, left and right), not (v, omega).
        self.wheel_commands = bool(getattr(self.controller, "wheel_commands", False))
        # Frames handed to the capture and not yet settled, in order; and those that reached the decoder, found or
        # not, on their way to the estimator: [arrival time, frame, (time, encoder angles) once due].
        self.frames: deque[_Frame] = deque()
        self.in_flight: deque[list] = deque()
        # Each run's own parts, made by reset(seed).
        self.plan: Plan | None = None
        self.dropout: FrameDropout | None = None
        self.tracker: PoseTracker | None = None
        self.encoders: Encoders | None = None
        self.estimator: ResetEstimator | None = None  # or the FusedEstimator that extends it
        self.wheel_loops: list[WheelSpeedPI] = []
        self.scoring_path: PathGeometry | None = None
        self.timeout = math.inf
        self.state: _RunState | None = None

    def reset(self, seed: int = 0) -> Plan:
        """Plan from this seed and put the robot back on its start; raises NoPathError or InvalidPathError."""
        s, model, d, key = self.scenario, self.model, self.data, self.stream
        if self.lane is None:  # a fleet resets the world it shares, and places its movers, before its lanes
            mujoco.mj_resetData(model, d)
            mujoco.mj_forward(model, d)
        problem = problem_for(s, self.robot)
        if self.moving is not None:  # planned around the world as known at the start, each mover swept ahead
            if self.lane is None:
                self.data.mocap_pos[:] = self.moving.movers.mocap(0.0)
                mujoco.mj_forward(model, d)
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
            if self.moving is None or self.replan_mode == "never" or not _has_path(problem_for(s, self.robot, True)):
                raise  # nothing that moves is in the way: waiting opens nothing
            self.plan = Plan.of_path(problem, problem.start_xy[None].copy(), 0.0)
        self.replan_rng = np.random.default_rng([seed, 3, *key])
        self._settle_all()  # a run stopped early leaves no frame behind in the capture
        self.capture.reset(seed, key)
        self.dropout = FrameDropout(s.camera.dropout, s.camera.dropout_burst_frames, np.random.default_rng([seed, 2]))
        self.tracker = PoseTracker(s.estimator, max_gap_s=5.0 / s.camera.fps)
        self.encoders = Encoders(s.odometry, self.robot.wheel_radius, self.robot.half_track)
        estimator = ESTIMATORS[s.estimator.kind]
        self.estimator = estimator(s.estimator, self.encoders.wheel_radius, self.encoders.half_track)
        self.estimator.reset(0.0, self._encoders())
        self.in_flight.clear()  # poses of a run stopped early that never arrived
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
        self.state = _RunState()
        self.path = self.plan.path  # the path in force: the plan's, then each replan's
        if self.moving is not None:
            self.state.planned_with = self.moving.planned_velocities(0.0)
            self.state.next_replan = s.planner.replan_period_s
            if len(self.plan.path) == 1 and not np.allclose(problem.start_xy, problem.goal_xy):
                self._stop(0.0, Hold.NO_PATH, "no path at the start: holding, planning again")
        return self.plan

    @property
    def done(self) -> bool:
        return self.state is not None and self.state.status is not None

    def step(self) -> None:
        """One control period: the controller on the current estimate, then physics (and frames) until the next."""
        st, d = self.state, self.data
        if st is None:
            raise RuntimeError(
                "Simulation.step() before reset(seed): reset plans the run and puts the robot on its start"
            )
        if st.status is not None:
            return
        started = time.perf_counter()
        for k in range(self.control_every):
            if not self._begin_physics_step(k):
                break
            if st.mover_steps is not None:
                self.data.mocap_pos[:] = st.mover_steps[k]
            self._drive_wheels()
            t0 = time.perf_counter()
            mujoco.mj_step(self.model, d)
            st.timing.physics_s += time.perf_counter() - t0
            if self._after_physics_step():
                self._collided()
                break
        self._end_period()
        if self.realtime:  # sim time never runs ahead of the wall clock's since the run began
            ahead = d.time - (st.wall_s + time.perf_counter() - started)
            if ahead > 0:
                time.sleep(ahead)
        st.wall_s += time.perf_counter() - started

    def _begin_physics_step(self, k: int) -> bool:
        """What comes before the k-th physics step of a control period: frames and poses due, and at the period's
        start the controller; whether the run goes on to the physics step (False: it has ended)."""
        st = self.state
        self._arrivals()
        if k == 0:
            self._deliver()
            try:
                self._control()
            except (PluginFailed, ControllerSilent) as error:  # the run ends, and says so in its summary
                st.status, st.failure = Status.CONTROLLER_FAILED, str(error)
                return False
            if st.status is not None:  # a replan that failed
                return False
            if self.controller.done and self._stopped() and st.hold is None:
                st.status = self._judge()
                return False
            if self.lane is None and self.moving is not None:  # a fleet moves its obstacles itself
                st.mover_steps = self._mover_steps()
        return True

    def _collided(self) -> None:
        """The run ends on a touch: the smallest gap is at most zero."""
        st = self.state
        st.status = Status.COLLISION
        self._clearance(true_pose(self.data, self.ids))
        st.min_clearance = min(st.min_clearance, 0.0)

    def _end_period(self) -> None:
        """A control period's end: the poses due delivered; the run timed out if it has gone on too long."""
        st = self.state
        self._deliver()
        if st.status is None and self.data.time > self.timeout:
            self._settle_all()
            st.status = Status.TIMEOUT if st.detected else Status.NEVER_DECODED
            if st.hold is not None:  # not the controller's doing: the loop held the robot, and says why
                st.failure = f"held since {st.held_since:.2f} s sim: {HOLD_REASONS[st.hold]}"

    def _arrivals(self) -> None:
        """What each physics step begins with: the frame that is due handed to the capture, and the poses whose
        latency has passed stamped for the estimator."""
        st, d = self.state, self.data
        if d.time + 1e-9 >= st.next_frame:
            self._deliver()  # the frame's window is placed by the estimate with every pose already due
            self._frame()
        if self.in_flight and self.in_flight[-1][2] is None and self.in_flight[0][0] <= d.time + 1e-9:
            self._mark_due()

    def observe(self) -> np.ndarray | None:
        """The estimate (x, y, theta) the controller will be given at the next step(), as it will be given it: the
        frame due now captured, every pose due delivered, odometry to now (None before the first decoded frame).
        The next step() then finds nothing left to do before it asks the controller, so its numbers are those of a
        run never observed."""
        if self.state is None:
            raise RuntimeError("Simulation.observe() before reset(seed): there is no run to observe")
        if self.state.status is None:
            self._arrivals()
            self._deliver()
        return self.estimator.odometry(self.data.time, self._encoders())

    def progress(self) -> "Progress":
        """Where the run stands now, as a caller outside the loop may read it (the Gym env's info)."""
        st = self.state
        if st is None:
            raise RuntimeError("Simulation.progress() before reset(seed): there is no run")
        cross = np.abs(np.array(st.cross_track)) if st.cross_track else np.zeros(0)
        return Progress(
            t=float(self.data.time),
            true_pose=true_pose(self.data, self.ids),
            status=st.status,
            path=self.path,
            plan_length_m=float(self.plan.length),
            frames=st.frames,
            detected=st.detected,
            cross_track_rms_m=float(np.sqrt(np.mean(cross**2))) if len(cross) else None,
            min_clearance_m=None if math.isinf(st.min_clearance) else float(st.min_clearance),
        )

    def conclude(self) -> Status | None:
        """The testbed's verdict now for a run whose controller never says it is done (a learning agent's): "goal
        reached" once the robot has stopped within the goal's tolerance; the run's status, None while it runs."""
        st = self.state
        if st is not None and st.status is None and self._stopped() and self._judge() is Status.GOAL_REACHED:
            st.status = Status.GOAL_REACHED
        return None if st is None else st.status

    def result(self) -> Outcome:
        """What the run measured; the first call also sends what the log still buffers."""
        st = self.state
        if st is None:
            raise RuntimeError("Simulation.result() before reset(seed): there is no run to report")
        if not st.closed:
            t0 = time.perf_counter()
            self._settle_all()  # frames still on their way are counted and recorded, as they were decoded
            self.log.send()  # the frames still encoding, and the last buffered seconds
            st.timing.log_s += time.perf_counter() - t0
            st.wall_s += time.perf_counter() - t0
            st.closed = True
        return Outcome(
            status=st.status or "interrupted",
            failure=st.failure,
            planner=self.planner_name,
            controller=self.controller_name,
            reached_goal=st.status is Status.GOAL_REACHED,
            collision=st.status is Status.COLLISION,
            sim_time_s=float(self.data.time),
            wall_time_s=st.wall_s,
            steps=st.step,
            final_pose=true_pose(self.data, self.ids),
            frames=st.frames,
            detected=st.detected,
            windows=st.windows,
            times=np.array(st.times),
            true_poses=np.array(st.true_poses).reshape(-1, 3),
            estimates=np.array(st.estimates).reshape(-1, 3),
            cross_track=np.array(st.cross_track),
            estimate_errors=np.array(st.estimate_errors).reshape(-1, 2),
            voltages=np.array(st.voltages).reshape(-1, 2),
            timing=st.timing,
            last_frame=st.last_frame,
            control={**self.controller.link_report(), "clamped": st.clamped}
            if isinstance(self.controller, ExternalController)
            else None,
            calibration={
                "source": self.decoder_camera.source,
                "reprojection_rms_px": self.decoder_camera.reprojection_rms_px,
            },
            replans=st.replans,
            replan_times=np.array(st.replan_times),
            safety_stops=st.safety_stops,
            min_clearance=st.min_clearance,
            max_tilt_deg=math.degrees(math.acos(max(-1.0, min(1.0, st.least_upright)))),
        )

    def close(self) -> None:
        """Free the renderers' GL contexts and stop the capture's process, if it has one."""
        try:
            self.capture.close()
        finally:
            self.camera.close()

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def recording(self) -> bool:
        """Whether a recording takes the run (the log is not the NullLog)."""
        return type(self.log) is not NullLog

    @property
    def detector(self) -> TagDetector:
        """The loop's tag decoder, when it captures inline (between steps only)."""
        if not isinstance(self.capture, InlineCapture):
            raise AttributeError("the decoder runs in the capture's process")
        return self.capture.capture.detector

    def wheel_setpoints(self, v: float, omega: float) -> tuple[float, float]:
        """(left, right) wheel speeds for (v, omega), scaled down together to stay under the wheel limit."""
        return self.limit_wheels(*wheel_speeds(v, omega, self.robot.wheel_radius, self.robot.half_track))

    def limit_wheels(self, left: float, right: float) -> tuple[float, float]:
        """(left, right) wheel speeds (rad/s) scaled down together to stay under the wheel limit."""
        scale = max(abs(left), abs(right)) / self.max_wheel_speed
        if scale > 1.0:
            left, right = left / scale, right / scale
        return left, right

    def _judge(self) -> Status:
        """The testbed's verdict on a controller that says it is done: stopped within the goal's tolerance?"""
        s, final = self.scenario, true_pose(self.data, self.ids)
        position = math.hypot(final[0] - s.goal.x, final[1] - s.goal.y)
        heading = abs(math.degrees(wrap_angle(final[2] - s.goal.theta)))
        return (
            Status.GOAL_REACHED
            if position <= s.goal_tolerance_m and heading <= s.goal_tolerance_deg
            else Status.OFF_GOAL
        )

    def _encoders(self) -> tuple[float, float]:
        """(left, right) wheel angles (rad) as the encoders count them."""
        left, right = self.ids.encoders
        return self.encoders.read((float(self.data.sensordata[left]), float(self.data.sensordata[right])))

    def _mark_due(self) -> None:
        """Stamp the frames whose latency has passed with now and the encoders: the estimator takes them so."""
        now = self.data.time
        angles = None
        for entry in self.in_flight:
            if entry[0] > now + 1e-9:
                break
            if entry[2] is None:
                angles = angles or self._encoders()
                entry[2] = (now, angles)

    def _deliver(self) -> None:
        """Hand the estimator every decoded pose that is due, stamped with its exposure time, at the time and
        encoder angles of its arrival; the frame sinks see every frame that reached the decoder, found or not."""
        while self.in_flight and self.in_flight[0][2] is not None:
            _, frame, (arrival, angles) = self.in_flight.popleft()
            result = self._settle(frame)
            if result.found is not None:
                self.estimator.camera(frame.exposed, result.found.pose.copy(), arrival, angles)
                self.log.arrival(frame.step, arrival, frame.exposed)
            tags = {} if result.found is None else {self.scenario.robot.tag.id: result.found.corners}
            for sink in self.frame_sinks:
                sink.frame(frame.exposed, tags)

    def _frame(self) -> None:
        """Hand a frame to the capture: what the shutter sees (the state now, the robot over the exposure), the
        estimate's prediction, and whether the frame is lost or recorded whole; keep what it is scored against."""
        st, d, c = self.state, self.data, self.scenario.camera
        st.next_frame += 1.0 / c.fps
        st.frames += 1
        exposure = c.exposure_s
        now, exposed = d.time, d.time - exposure / 2
        lost = self.dropout.next_lost() or c.occlusion_start_s <= exposed < c.occlusion_start_s + c.occlusion_s
        record = now + 1e-9 >= st.next_record
        if record:
            st.next_record += 1.0 / min(c.record_fps, c.fps)
            record = self.records_frames  # a fleet's frames are recorded whole by its first robot's lane alone
        if record and self.moving is not None and self.moving.movers.any and self.recording:
            where = self.data.mocap_pos
            there = mocap_there(where[:, 2])
            self.log.movers(
                st.step,
                now,
                self.mover_rows,
                there,
                where[:, :2],
                self.obstacle_radii[self.mover_rows],
                self.scenario.sim.obstacle_height,
            )
        predicted = self.estimator.pose
        at_exposure = self._true_poses_at(np.array([exposed]))[0] if exposure > 0 else None
        job = FrameJob(
            qpos=d.qpos.copy(),
            exposure_poses=self._exposure_poses(exposure) if exposure > 0 else np.zeros((0, 3)),
            still_pose=at_exposure if record else None,
            predicted=None if predicted is None else predicted.copy(),
            lost=lost,
            record=record,
            recording=self.recording,
            mocap=None if self.moving is None else self.data.mocap_pos.copy(),
        )
        now_pose = true_pose(d, self.ids)
        frame = _Frame(
            self.capture.submit(job),
            st.step,
            now,
            exposed,
            now_pose if at_exposure is None else at_exposure,
            true_velocity(d, self.ids),
            now_pose,
            record,
        )
        self.frames.append(frame)
        if not lost:
            self.in_flight.append([now + c.latency_s, frame, None])
            if c.latency_s == 0.0:
                self._mark_due()

    def _settle(self, frame: "_Frame") -> FrameResult:
        """The frame's capture, waited for, and every frame's before it: scored against the truth and logged."""
        while self.frames and frame.result is None:
            self._score(self.frames.popleft())
        return frame.result

    def _settle_all(self) -> None:
        """Every frame handed to the capture, waited for, scored and logged."""
        while self.frames:
            self._score(self.frames.popleft())

    def _score(self, frame: "_Frame") -> None:
        """A captured frame into the run: its timing, its pose against the truth, the recording."""
        st, log = self.state, self.log
        result = frame.result = frame.ticket.result()
        st.timing.render_s += result.render_s
        st.timing.detect_s += result.detect_s
        t0 = time.perf_counter()
        step, now, found = frame.step, frame.now, result.found
        if found is not None:
            st.detected += 1
            moving = self.tracker.update(now, found.pose)
            velocity, truth = frame.velocity, frame.truth
            true_speed = velocity[0] * math.cos(truth[2]) + velocity[1] * math.sin(truth[2])
            error = (math.hypot(*(found.pose[:2] - truth[:2])), wrap_angle(found.pose[2] - truth[2]))
            st.estimate_errors.append(error)
            log.velocity(step, now, (moving.speed, moving.yaw_rate), (true_speed, velocity[2]))
            log.decoded(step, now, found.pose)
            log.errors_estimate(step, now, error[0], math.degrees(error[1]))
        if result.read is not None:
            st.windows += 1
            window = result.window
            log.window(step, now, result.read, self.pinhole.K, (window.x0, window.y0))
        # The recording shows what the decoder saw: the degraded grey frame whenever the camera is not ideal.
        seen = delivered = None
        if frame.record and result.full is not None:
            seen = result.full[0] if self.optics_ideal else result.full[1]
            delivered = result.full[1]
            st.last_frame = result.full[0]
        log.frame(step, now, seen, None if found is None else found.corners, delivered)
        log.truth(step, now, frame.true_pose)
        st.timing.log_s += time.perf_counter() - t0

    def _exposure_poses(self, exposure: float) -> np.ndarray:
        """The robot's true poses (k, 3) at the instants rendered over an exposure ending now: as many as keep the
        tag's motion between two of them under BLUR_STEP_PX (1 for a robot at rest, at most MAX_EXPOSURE_RENDERS)."""
        now = self.data.time
        ends = self._true_poses_at(np.array([now - exposure, now]))
        travel_m = (
            math.hypot(*(ends[1, :2] - ends[0, :2])) + abs(wrap_angle(ends[1, 2] - ends[0, 2])) * self.tag_reach_m
        )
        travel_px = travel_m * self.plate_m_to_px
        count = int(min(max(math.ceil(travel_px / BLUR_STEP_PX), 1), MAX_EXPOSURE_RENDERS))
        return self._true_poses_at(now - exposure + exposure * (np.arange(count) + 0.5) / count)

    def _true_poses_at(self, instants: np.ndarray) -> np.ndarray:
        """MuJoCo's poses (k, 3) at recent times (k,), interpolated between the control steps recorded (and now)
        along the shorter turn; held at the ends."""
        st = self.state
        times = st.times[-20:] + [self.data.time]
        poses = st.true_poses[-20:] + [true_pose(self.data, self.ids)]
        out = np.empty((len(instants), 3))
        for row, t in enumerate(instants.tolist()):
            i = bisect.bisect_right(times, t)
            if i == 0 or i == len(times):
                out[row] = poses[0 if i == 0 else -1]
                continue
            (t0, t1), (x0, y0, theta0), (x1, y1, theta1) = times[i - 1 : i + 1], poses[i - 1], poses[i]
            f = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
            out[row] = x0 + f * (x1 - x0), y0 + f * (y1 - y0), wrap_angle(theta0 + f * wrap_angle(theta1 - theta0))
        return out

    def _control(self) -> None:
        """Dead-reckon the estimate, step the controller on it, score the true cross-track against the plan."""
        st, d = self.state, self.data
        t0 = time.perf_counter()
        estimate = self.estimator.odometry(d.time, self._encoders())
        if estimate is not None:
            if self.moving is not None:
                self._guard(estimate, d.time)
            if st.status is not None:
                return
            # A held robot brakes no harder than its tyres and its caster carry; a fleet's robot also follows a command
            # that jumps no faster (a robot alone is planned for from where it stops instead: _braking_rest).
            if st.hold is not None:
                st.setpoints = self._braked(st.setpoints)
            elif self.lane is None:
                st.setpoints = self._command(estimate, d.time)
            else:
                st.setpoints = self._slewed(st.setpoints, self._command(estimate, d.time))
            self.log.fused(st.step, d.time, estimate, self.estimator.covariance, self.estimator.twist)
        truth = true_pose(d, self.ids)
        self._clearance(truth)
        st.times.append(d.time)
        st.true_poses.append(truth)
        st.estimates.append(estimate if estimate is not None else np.full(3, np.nan))
        velocity = true_velocity(d, self.ids)
        if self.log_control:
            t1 = time.perf_counter()
            self._log_state(truth, velocity)
            st.timing.rosbag_s += time.perf_counter() - t1
        if math.hypot(velocity[0], velocity[1]) > TRACKING_SPEED and self.scoring_path.length > 0:
            st.path_hint, _, e_y, e_theta, _ = path_errors(self.scoring_path, truth, st.path_hint)
            st.cross_track.append(e_y)
            self.log.errors_tracking(st.step, d.time, e_y, math.degrees(e_theta))
        st.timing.control_s += time.perf_counter() - t0

    def _log_state(self, truth: np.ndarray, velocity: np.ndarray) -> None:
        """What a control step hands the logs beside the estimate: the true pose and velocity, the wheels' command
        as (v, omega), and the wheels' angles, speeds and motor torques."""
        st, d, log, r = self.state, self.data, self.log, self.robot
        log.ground_truth(st.step, d.time, truth, velocity)
        left, right = st.setpoints
        log.command(
            st.step, d.time, 0.5 * r.wheel_radius * (left + right), r.wheel_radius * (right - left) / (2 * r.half_track)
        )
        speeds = tuple(self._sensors.item(address) for address in self.ids.wheel_speeds)
        torques = tuple(self.motors[wheel].torque_constant * self._current(wheel, speeds[wheel]) for wheel in range(2))
        log.wheels(st.step, d.time, tuple(d.qpos.item(address) for address in self.ids.wheel_qpos), speeds, torques)

    def _command(self, estimate: np.ndarray, t: float) -> tuple[float, float]:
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

    def _clearance(self, truth: np.ndarray) -> None:
        """The smallest gap yet between the robot's footprint and an obstacle there (sampled each control step, and
        at a collision): a bound from the circumscribed circle first, the footprint only where it could be smaller."""
        st = self.state
        centres, radii = self.obstacle_centres, self.obstacle_radii
        if not len(radii):
            return
        if self.moving is not None:
            centres = centres.copy()
            where = self.data.mocap_pos
            centres[self.mover_rows] = where[:, :2]
            there = np.ones(len(radii), dtype=bool)
            there[self.mover_rows] = mocap_there(where[:, 2])
            centres, radii = centres[there], radii[there]
        bound = np.hypot(centres[:, 0] - truth[0], centres[:, 1] - truth[1]) - radii - self.robot.circumscribed_radius
        near = bound < st.min_clearance
        if near.any():
            gap = footprint_clearance(self.robot.footprint, truth, centres[near], radii[near])
            st.min_clearance = min(st.min_clearance, gap)

    def _mover_steps(self) -> np.ndarray:
        """Where each mocap body is at each physics step (control_every, k, 3) of the period starting now: exact at
        its ends, linear between; exact at every step for a mover that appears in it."""
        movers, n, t0, st = self.moving.movers, self.control_every, self.data.time, self.state
        # The last period's far end is this one's near end.
        a = st.mover_end[1] if st.mover_end is not None and st.mover_end[0] == t0 else movers.mocap(t0)
        b = movers.mocap(t0 + n * self.timestep)
        st.mover_end = t0 + n * self.timestep, b
        table = a[None] + (b - a)[None] * (np.arange(n) / n)[:, None, None]
        appearing = a[:, 2] != b[:, 2]
        if appearing.any():
            for j in range(n):
                table[j, appearing] = movers.mocap(t0 + j * self.timestep)[appearing]
        return table

    def _guard(self, estimate: np.ndarray, t: float) -> None:
        """In a world that moves, before the controller's step: replan when the mode says to (from the estimate),
        and stop the robot when an obstacle is predicted within its reach before it could brake."""
        st, w, mode = self.state, self.moving, self.replan_mode
        due = mode != "never" and ((st.hold is not None and t >= st.next_replan) or st.replan_now)
        if mode == "periodic":
            due = due or t >= st.next_replan
        elif mode == "on_change" and t >= st.next_check:
            st.next_check = t + CHECK_PERIOD_S
            st.path_index = path_errors(self.scoring_path, estimate, st.path_index)[0]
            due = (
                due
                or w.velocities_changed(t, st.planned_with)
                or w.path_blocked(t, estimate[:2], self.path, st.path_index)
            )
        near_goal = math.hypot(estimate[0] - self.scenario.goal.x, estimate[1] - self.scenario.goal.y) < NO_REPLAN_M
        due = due and t >= st.braking_until  # braking to the stop its path in force was planned from: committed
        if due and t - st.last_replan >= MIN_REPLAN_INTERVAL_S - 1e-9 and (st.hold is not None or not near_goal):
            self._replan(estimate, t)
            if st.status is not None:
                return
        if t < st.next_look and st.hold != "safety":
            return
        # The safety layer looks every SAFETY_PERIOD_S (at least every control period): the time to its next look
        # is part of the reaction it allows.
        period = max(SAFETY_PERIOD_S, 1.0 / self.scenario.controller.rate_hz)
        st.next_look = t + period - 1e-9
        speed = self._commanded_speed()
        st.path_index, s_now, *_ = path_errors(self.scoring_path, estimate, st.path_index)
        cruise, latency = self.scenario.controller.cruise_speed, self.scenario.camera.latency_s
        if st.hold == "safety":
            # Only a replan hands the robot back: its new path, driven at cruise, must keep clear of every mover, or
            # at least be clearer than staying where it is (an obstacle coming at the robot at rest). A robot alone
            # is handed back once it has braked to rest: the controller would take it on at the hold's speed.
            if st.replanned_since_stop and (self.lane is not None or speed <= STOPPED_SPEED):
                look = look_s(cruise, period, latency)
                go = w.danger(t, self.scoring_path, 0.0, cruise, period)
                stay = w.danger(t, self.scoring_path, 0.0, 0.0, period, look)
                if go is None or go[0] >= w.release_gap:
                    self._release(t, "a replan's path is clear")
                elif stay is not None and stay[0] < w.stop_gap and go[0] > stay[0]:
                    self._release(t, "staying is worse than the replan's path")
                else:
                    st.replanned_since_stop = False
        elif st.hold is None and speed > 0.0:
            go = w.danger(t, self.scoring_path, s_now, speed, period)
            if go is not None and go[0] < w.stop_gap:
                # A stop helps only if standing here keeps further from the obstacle than going on: else the robot
                # goes on, and the planner is asked at once for a way out.
                stay = w.danger(t, self.scoring_path, s_now, 0.0, period, look_s(speed, period, latency))
                gap, obstacle = go
                if stay is None or stay[0] > gap:
                    self._stop(
                        t, Hold.SAFETY, f"safety stop: obstacles[{obstacle}] predicted {gap:.3f} m from the robot"
                    )
                else:
                    st.replan_now = True

    def _braked(self, setpoints: tuple[float, float]) -> tuple[float, float]:
        """A held robot's wheel setpoints one control period nearer rest: its speed down by SAFETY_DECELERATION's
        share (what the safety layer counts on), its turn by the controller's turn acceleration's. A stop at once
        from cruise pitches the robot 27 degrees onto its nose, the caster lifting and the deck striking the floor,
        and the tag's plate, tilted, reads 4 cm off: the filter then rejects the camera for seconds. A robot alone
        brakes at BRAKE_FACTOR times the controller's acceleration instead (1.2 m/s^2 by default, pitch under 1 deg):
        at the safety layer's 0.6 it went twice as far toward what it stopped for, and `patrol` under every
        imperfection ran into a mover it had stopped for in time."""
        c = self.scenario.controller
        braking = SAFETY_DECELERATION if self.lane is not None else BRAKE_FACTOR * c.acceleration
        return self._slewed(setpoints, (0.0, 0.0), braking, c.turn_acceleration)

    def _slewed(
        self,
        previous: tuple[float, float],
        wanted: tuple[float, float],
        acceleration: float | None = None,
        turn_acceleration: float | None = None,
    ) -> tuple[float, float]:
        """The wheel setpoints `wanted`, their speed and turn changed from `previous` by at most `acceleration`
        (m/s^2) and `turn_acceleration` (rad/s^2) a control period; by default SLEW_FACTOR times the controller's (a
        command that binds them is one that jumps: after a hold, or a replan)."""
        c, r, half = self.scenario.controller, self.robot.wheel_radius, self.robot.half_track
        period = 1.0 / c.rate_hz
        dv = period * (SLEW_FACTOR * c.acceleration if acceleration is None else acceleration)
        dw = period * (SLEW_FACTOR * c.turn_acceleration if turn_acceleration is None else turn_acceleration)
        v0, w0 = body_velocity(*previous, r, half)
        v1, w1 = body_velocity(*wanted, r, half)
        if abs(v1 - v0) <= dv and abs(w1 - w0) <= dw:
            return wanted
        v, omega = min(max(v1, v0 - dv), v0 + dv), min(max(w1, w0 - dw), w0 + dw)
        return self.limit_wheels(*wheel_speeds(v, omega, r, half))

    def _commanded_speed(self) -> float:
        """The forward speed (m/s) the last wheel setpoints ask for."""
        left, right = self.state.setpoints
        return 0.5 * self.robot.wheel_radius * (left + right)

    def _stop(self, t: float, why: Hold, text: str) -> None:
        st = self.state
        if st.hold is None:
            st.safety_stops += 1
            st.held_since = t
            self.log.event(Event.SAFETY, st.step, t, text, warn=True)
        st.hold = why
        st.replanned_since_stop = False
        st.next_replan = min(st.next_replan, t)  # and plan round it at once (when the mode replans at all)

    def _release(self, t: float, why: str) -> None:
        st = self.state
        st.hold = None
        self.log.event(Event.SAFETY, st.step, t, f"moving again: {why}")

    def _replan(self, estimate: np.ndarray, t: float) -> None:
        """Plan again from the estimate, in the world as known now; hand the new path to the controller. No path now
        holds the robot, and it tries again a replan period later; a planner's failure ends the run."""
        st, s = self.state, self.scenario
        st.last_replan, st.replan_now = t, False
        st.next_replan = t + (s.planner.replan_period_s if self.replan_mode == "periodic" else MIN_REPLAN_INTERVAL_S)
        started = time.perf_counter()
        try:
            plan = self._plan_from(self.moving.problem(t, estimate))
            # A robot alone at speed that the new path would turn round brakes along the path in force first, and
            # is planned for from where it comes to rest: stopping at once from cruise pitched it 27 deg.
            rest = self._braking_rest(estimate, plan.path)
            if rest is not None:
                plan = self._plan_from(self.moving.problem(t, rest))
                st.braking_until = t + self._commanded_speed() / self._braking() + BRAKING_GRACE_S
        except NoPathError:
            st.replans += 1
            st.replan_times.append(time.perf_counter() - started)
            if st.hold != "safety":  # a safety stop stays one: only a clear path ends it
                self._stop(t, Hold.NO_PATH, "no path now: holding, planning again")
            st.next_replan = t + MIN_REPLAN_INTERVAL_S
            self.log.event(Event.REPLAN, st.step, t, "replan: no path now", warn=True)
            return
        except (InvalidPathError, PluginFailed) as error:
            st.status, st.failure = Status.PLANNER_FAILED, str(error)
            return
        elapsed = time.perf_counter() - started
        st.replans += 1
        st.replan_times.append(elapsed)
        self.path = plan.path
        self.scoring_path = path_geometry(plan.path)
        st.path_hint = st.path_index = 0
        st.planned_with = self.moving.planned_velocities(t)
        follow = getattr(self.controller, "follow", None)
        try:
            if callable(follow):
                follow(plan.path.copy())
            else:
                self.controller.reset(plan.path.copy(), np.array([s.goal.x, s.goal.y, s.goal.theta]))
        except (Exception, SystemExit) as error:  # a user's controller may raise anything, exit included
            raise failed("controller", self.controller_name, error) from None
        if st.hold == "no path":
            self._release(t, "a path opened")
            # A robot held for want of a path has the time its new path needs from now on.
            self.timeout = max(self.timeout, t + run_timeout(s.sim, s.controller, plan.length))
        elif st.hold == "safety":
            st.next_replan = t + MIN_REPLAN_INTERVAL_S  # held, it looks for a way out at the fastest rate
        st.replanned_since_stop = True
        self.log.plan_version(st.step, t, plan.path)
        self.log.event(Event.REPLAN, st.step, t, f"replan {st.replans}: {1e3 * elapsed:.1f} ms, {plan.length:.3f} m")

    def _plan_from(self, problem) -> Plan:
        """A replan of this problem, at the scenario's budget and spacing."""
        p = self.scenario.planner
        return replan(self.planner, problem, self.replan_rng, p.replan_budget_s, p.spacing_m, self.planner_name)

    def _braking(self) -> float:
        """The deceleration (m/s^2) the robot stops at before a turn: BRAKE_FACTOR times the controller's."""
        return BRAKE_FACTOR * self.scenario.controller.acceleration

    def _braking_rest(self, estimate: np.ndarray, path: np.ndarray) -> np.ndarray | None:
        """Where a robot alone at speed comes to rest braking along the path in force, as a pose (3,), when `path`
        (a replan's, from the estimate) leaves that path's course by more than FOLLOW_TURN_DEG; else None."""
        speed, course = self._commanded_speed(), self.scoring_path
        if self.lane is not None or speed <= STOPPED_SPEED or course.length == 0.0 or len(path) < 2:
            return None
        _, s, *_ = path_errors(course, estimate, self.state.path_index)
        _, heading = _point_on(course, s)
        if abs(wrap_angle(math.atan2(*(path[1] - path[0])[::-1]) - heading)) <= math.radians(FOLLOW_TURN_DEG):
            return None
        rest, heading = _point_on(course, min(s + speed * speed / (2.0 * self._braking()), course.length))
        return np.array([*rest, heading])

    def _stopped(self) -> bool:
        velocity = true_velocity(self.data, self.ids)
        return math.hypot(velocity[0], velocity[1]) < STOPPED_SPEED and abs(velocity[2]) < STOPPED_YAW

    def _drive_wheels(self) -> None:
        """Before a physics step: the wheel PIs from the wheels' speeds to the motors' voltages."""
        st = self.state
        (motor_left, motor_right), (speed_left, speed_right) = self.ids.motors, self.ids.wheel_speeds
        sensors, ctrl = self._sensors, self._ctrl
        t0 = time.perf_counter()
        left, right = sensors.item(speed_left), sensors.item(speed_right)
        volts_left = self.wheel_loops[0].step(st.setpoints[0], left, self.timestep)
        volts_right = self.wheel_loops[1].step(st.setpoints[1], right, self.timestep)
        ctrl[motor_left], ctrl[motor_right] = volts_left, volts_right
        st.voltages.append((volts_left, volts_right))
        st.wheels_at = self.data.time, left, right, volts_left, volts_right
        st.timing.control_s += time.perf_counter() - t0

    def _after_physics_step(self) -> bool:
        """After a physics step: the motors logged (as they were driven into it); whether a robot geom touched an
        obstacle."""
        st, sensors = self.state, self._sensors
        t0 = time.perf_counter()
        st.least_upright = min(st.least_upright, self.data.xmat.item(self.ids.chassis, 8))  # the body's z, up's share
        if self.moving is None:
            touching = is_touching(sensors, self.touch_sensor)
        else:  # the fixed obstacles' sensor and each mover's
            touching = any(sensors.item(address) > 0 for address in self.touch_sensors)
        if self.log_motors:
            now, left, right, volts_left, volts_right = st.wheels_at
            currents = (self._current(0, left), self._current(1, right))
            self.log.motors(st.step, now, (volts_left, volts_right), currents, (left, right), st.setpoints)
        st.step += 1
        st.timing.log_s += time.perf_counter() - t0
        return touching

    def _current(self, wheel: int, speed: float) -> float:
        """Armature current (A): MuJoCo's state with inductance (eq. 11), else eq. 12's (V - K_t phi_dot) / R_a."""
        act = self.ids.motor_act[wheel]
        if act is not None:
            return float(self.data.act[act])
        motor = self.motors[wheel]
        voltage = float(self.data.ctrl[self.ids.motors[wheel]])
        return (voltage - motor.torque_constant * speed) / motor.resistance


@dataclass
class _Frame:
    """A frame handed to the capture: its result to come, and what it is scored and logged with."""

    ticket: Ticket
    step: int
    now: float  # sim time of the frame (the shutter closing)
    exposed: float  # its time stamp: mid-exposure
    truth: np.ndarray  # MuJoCo's pose at the exposure
    velocity: np.ndarray  # MuJoCo's (xdot, ydot, thetadot) at the frame
    true_pose: np.ndarray  # MuJoCo's pose at the frame
    record: bool
    result: FrameResult | None = None


@dataclass(frozen=True)
class Progress:
    """A run's state now: sim time (s), MuJoCo's pose (x, y, theta), its status (None while it runs), the path in
    force (n, 2) and the first plan's length (m), frames taken and decoded, the true cross-track RMS (m) and the
    smallest clearance (m) so far (None before there is one)."""

    t: float
    true_pose: np.ndarray
    status: Status | None
    path: np.ndarray
    plan_length_m: float
    frames: int
    detected: int
    cross_track_rms_m: float | None
    min_clearance_m: float | None


@dataclass
class _RunState:
    """What changes over one run of the loop."""

    status: str | None = None
    failure: str | None = None  # what ended a run whose controller failed
    clamped: int = 0  # wheel commands past the motors' reach, scaled down
    setpoints: tuple[float, float] = (0.0, 0.0)
    next_frame: float = 0.0
    next_record: float = 0.0
    windows: int = 0  # frames the decoder read as a window
    step: int = 0
    frames: int = 0
    detected: int = 0
    path_hint: int = 0
    wall_s: float = 0.0
    closed: bool = False
    times: list = field(default_factory=list)
    true_poses: list = field(default_factory=list)
    estimates: list = field(default_factory=list)
    cross_track: list = field(default_factory=list)
    estimate_errors: list = field(default_factory=list)
    voltages: list = field(default_factory=list)
    timing: Timing = field(default_factory=Timing)
    last_frame: np.ndarray | None = None
    # The wheels as the last physics step was driven: (sim time, left and right speed, left and right voltage).
    wheels_at: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    # A world that moves: where each mover is over this control period, replans, holds and the safety layer.
    mover_steps: np.ndarray | None = None
    mover_end: tuple[float, np.ndarray] | None = None  # (sim time, mocap positions) at the end of the period
    next_look: float = 0.0  # when the safety layer looks next
    replan_now: bool = False  # the safety layer asks for a way out
    hold: Hold | None = None  # why the robot is held at rest (HOLD_REASONS)
    held_since: float = 0.0  # when the hold in force began (s sim)
    replanned_since_stop: bool = False  # a safety stop ends only with a replan whose path is clear
    replans: int = 0
    replan_times: list = field(default_factory=list)
    safety_stops: int = 0
    last_replan: float = -math.inf
    next_replan: float = math.inf
    next_check: float = 0.0
    path_index: int = 0  # the estimate's nearest point on the path in force
    planned_with: np.ndarray | None = None  # the known obstacle velocities the path in force was planned with
    min_clearance: float = math.inf
    braking_until: float = -math.inf  # a robot braking onto a sharp corner of its path is not replanned before this
    least_upright: float = 1.0  # the smallest cosine of the body's tilt yet (its z axis against the world's)


def _has_path(problem) -> bool:
    """Whether any path keeps the problem's clearance (the exact planner's answer)."""
    try:
        exact_shortest_path(problem)
    except NoPathError:
        return False
    return True


def _point_on(path: PathGeometry, s: float) -> tuple[np.ndarray, float]:
    """The path's point (2,) at arc length s (m, within its length) and its heading there (rad)."""
    k = min(int(np.searchsorted(path.s, s, side="right")) - 1, len(path.s) - 2)
    span = path.s[k + 1] - path.s[k]
    share = (s - path.s[k]) / span if span > 0 else 0.0
    return path.points[k] + share * (path.points[k + 1] - path.points[k]), float(path.heading[k])


def _shown(value: object) -> str:
    """A value as a message shows it: its repr, cut short."""
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."
