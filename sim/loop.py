"""The closed loop: physics at the model step, the wheel PI at the same rate, the path controller at its rate,
camera frames at the camera rate, the decoded tag pose in the loop and wheel odometry between frames.

Ground truth is read only for scoring and logging; the controller sees the camera and the encoders.
"""

import math
import sys
import time
from dataclasses import dataclass, field

import cv2
import mujoco
import numpy as np

from planner.pso_planner import Plan
from sim.camera import OverheadCamera, SensorNoise, pinhole_model
from sim.controller import PathController, Phase, path_errors, wrap
from sim.estimator import EstimatorConfig, PoseTracker
from sim.kinematics import body_velocity, integrate_odometry, wheel_speeds
from sim.motor import motor_params
from sim.recording import RunLog
from sim.robot import RobotIds, RobotParams, resolve_ids
from sim.scenario import Scenario
from sim.state import true_pose, true_velocity
from sim.tag_detect import DetectorConfig, TagDetector
from sim.wheel_control import WheelControlConfig, WheelSpeedPI
from sim.world import obstacle_geoms

# Stopped means slower than this at the axle centre (m/s) and in yaw (rad/s).
STOPPED_SPEED, STOPPED_YAW = 0.002, 0.01
# Wheel-speed setpoints keep this margin below the no-load speed at the supply voltage.
WHEEL_SPEED_MARGIN = 0.8


@dataclass
class Timing:
    """Wall time (s) spent in each stage of the loop."""

    render_s: float = 0.0
    detect_s: float = 0.0
    physics_s: float = 0.0
    control_s: float = 0.0
    log_s: float = 0.0


@dataclass
class Outcome:
    """What a closed-loop run measured, against MuJoCo's ground truth."""

    reached_goal: bool
    collision: bool
    timed_out: bool
    sim_time_s: float
    wall_time_s: float
    steps: int
    final_pose: np.ndarray
    cross_track: np.ndarray  # true cross-track error (m) at each control step while tracking
    frames: int
    detected: int
    estimate_errors: np.ndarray  # (n, 2) position (m) and heading (rad) error of each decoded frame
    timing: Timing = field(default_factory=Timing)
    last_frame: np.ndarray | None = None
    driven: np.ndarray | None = None  # (n, 2) true axle-centre positions at each control step


def is_touching(data: mujoco.MjData, touching_pairs: np.ndarray) -> bool:
    """Whether any current contact is one of touching_pairs (ngeom, ngeom), a robot geom with an obstacle geom."""
    if data.ncon == 0:
        return False
    pairs = data.contact.geom
    return bool(touching_pairs[pairs[:, 0], pairs[:, 1]].any())


def robot_obstacle_pairs(model: mujoco.MjModel, robot: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """(ngeom, ngeom) bool: true where one geom is the robot's and the other an obstacle, either way round."""
    is_robot = np.zeros(model.ngeom, dtype=bool)
    is_robot[robot] = True
    is_obstacle = np.zeros(model.ngeom, dtype=bool)
    is_obstacle[obstacles] = True
    return np.outer(is_robot, is_obstacle) | np.outer(is_obstacle, is_robot)


class ClosedLoop:
    """One run of a scenario's world tracking a plan."""

    def __init__(
        self,
        scenario: Scenario,
        model: mujoco.MjModel,
        robot: RobotParams,
        plan: Plan,
        log: RunLog,
        rng: np.random.Generator,
    ) -> None:
        self.scenario = scenario
        self.model = model
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        self.ids: RobotIds = resolve_ids(model)
        self.robot = robot
        self.plan = plan
        self.log = log
        camera = scenario.camera
        self.camera = OverheadCamera(model, camera)
        self.noise = SensorNoise(camera.noise_std, camera.height, camera.width, rng)
        self.pinhole = pinhole_model(model, self.data, camera.width, camera.height)
        self.detector = TagDetector(self.pinhole, scenario.robot.tag, robot.plate_height, DetectorConfig())
        self.tracker = PoseTracker(EstimatorConfig(), max_gap_s=5.0 / camera.fps)
        self.controller = PathController(scenario.controller, plan.path, scenario.goal.theta)
        motors = [motor_params(model, a) for a in self.ids.motors]
        self.wheel_loops = [WheelSpeedPI(WheelControlConfig(), m) for m in motors]  # (left, right)
        self.max_wheel_speed = WHEEL_SPEED_MARGIN * min(m.no_load_speed(m.supply_voltage) for m in motors)
        self.touching_pairs = robot_obstacle_pairs(model, self.ids.geoms, obstacle_geoms(model))

    def wheel_setpoints(self, v: float, omega: float) -> tuple[float, float]:
        """(left, right) wheel speeds for (v, omega), scaled down together to stay under the wheel limit."""
        right, left = wheel_speeds(v, omega, self.robot.wheel_radius, self.robot.half_track)
        scale = max(abs(left), abs(right)) / self.max_wheel_speed
        if scale > 1.0:
            left, right = left / scale, right / scale
        return left, right

    def run(self, progress: bool) -> Outcome:
        """Simulate until the robot stops on the goal, touches an obstacle, or runs out of time."""
        d, dt = self.data, self.model.opt.timestep
        control_every = max(1, round(1.0 / (self.scenario.controller.rate_hz * dt)))
        timeout = self.scenario.sim.timeout_base_s + self.scenario.sim.timeout_per_m_s * self.plan.length
        self.state = _RunState(last_angles=self._encoders())
        started = last_report = time.perf_counter()
        reached = collision = False
        while d.time <= timeout:
            if d.time + 1e-9 >= self.state.next_frame:
                self._frame()
            if self.state.step % control_every == 0:
                self._control(control_every * dt)
                if self.controller.phase is Phase.DONE and self._stopped():
                    reached = True
                    break
            if self._physics_step():
                collision = True
                break
            if progress and time.perf_counter() - last_report > 0.5:
                last_report = time.perf_counter()
                _report(d.time, d.time / (last_report - started), self.controller.phase)
        if progress:
            sys.stderr.write("\r" + " " * 60 + "\r")
        t0 = time.perf_counter()
        self.log.close()  # the frames still encoding, and the last buffered seconds
        self.state.timing.log_s += time.perf_counter() - t0
        return self._outcome(reached, collision, time.perf_counter() - started)

    def _encoders(self) -> tuple[float, float]:
        """(left, right) wheel angles (rad)."""
        left, right = self.ids.encoders
        return float(self.data.sensordata[left]), float(self.data.sensordata[right])

    def _frame(self) -> None:
        """Render, decode, update the estimate; score it against the truth and log the frame."""
        st, d, log = self.state, self.data, self.log
        st.next_frame += 1.0 / self.scenario.camera.fps
        st.frames += 1
        t0 = time.perf_counter()
        rgb = self.camera.render(d)
        t1 = time.perf_counter()
        gray = self.noise.apply(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        found = self.detector.detect(gray, st.estimate)
        t2 = time.perf_counter()
        st.timing.render_s += t1 - t0
        st.timing.detect_s += t2 - t1
        now, truth = d.time, true_pose(d, self.ids)
        if found is not None:
            st.detected += 1
            # The decoded pose is the estimate as of now; odometry continues from here.
            st.estimate = found.pose.copy()
            st.last_angles, st.last_odometry = self._encoders(), now
            moving = self.tracker.update(now, found.pose)
            velocity = true_velocity(d, self.ids)
            true_speed = velocity[0] * math.cos(truth[2]) + velocity[1] * math.sin(truth[2])
            error = (math.hypot(*(found.pose[:2] - truth[:2])), wrap(found.pose[2] - truth[2]))
            st.estimate_errors.append(error)
            log.velocity(st.step, now, (moving.speed, moving.yaw_rate), (true_speed, velocity[2]))
            log.pose("/world/robot/estimated", "/world/trail/estimated", st.step, now, found.pose)
            log.errors_estimate(st.step, now, error[0], math.degrees(error[1]))
        log.frame(st.step, now, rgb, None if found is None else found.corners)
        log.pose("/world/robot/true", "/world/trail/true", st.step, now, truth)
        st.timing.log_s += time.perf_counter() - t2
        st.last_frame = rgb

    def _control(self, period: float) -> None:
        """Dead-reckon the estimate from the encoders, step the path controller, score the true cross-track."""
        st, d = self.state, self.data
        t0 = time.perf_counter()
        angles = self._encoders()
        if st.estimate is not None:
            span = d.time - st.last_odometry
            if span > 0:
                v_odo, w_odo = body_velocity(
                    (angles[1] - st.last_angles[1]) / span,
                    (angles[0] - st.last_angles[0]) / span,
                    self.robot.wheel_radius,
                    self.robot.half_track,
                )
                st.estimate = integrate_odometry(st.estimate, v_odo, w_odo, span)
            st.setpoints = self.wheel_setpoints(*self.controller.step(st.estimate, period))
        st.last_angles, st.last_odometry = angles, d.time
        truth = true_pose(d, self.ids)
        st.driven.append(truth[:2].copy())
        if self.controller.phase is Phase.TRACK:
            st.path_hint, _, e_y, e_theta, _ = path_errors(self.controller.path, truth, st.path_hint)
            st.cross_track.append(e_y)
            self.log.errors_tracking(st.step, d.time, e_y, math.degrees(e_theta))
        st.timing.control_s += time.perf_counter() - t0

    def _stopped(self) -> bool:
        velocity = true_velocity(self.data, self.ids)
        return math.hypot(velocity[0], velocity[1]) < STOPPED_SPEED and abs(velocity[2]) < STOPPED_YAW

    def _physics_step(self) -> bool:
        """Wheel PI to voltages, one physics step, the motors logged; whether a robot geom touched an obstacle."""
        st, d, ids = self.state, self.data, self.ids
        (motor_left, motor_right), (speed_left, speed_right) = ids.motors, ids.wheel_speeds
        (act_left, act_right), dt = ids.motor_act, self.model.opt.timestep
        now = d.time
        t0 = time.perf_counter()
        left, right = float(d.sensordata[speed_left]), float(d.sensordata[speed_right])
        d.ctrl[motor_left] = self.wheel_loops[0].step(st.setpoints[0], left, dt)
        d.ctrl[motor_right] = self.wheel_loops[1].step(st.setpoints[1], right, dt)
        t1 = time.perf_counter()
        mujoco.mj_step(self.model, d)
        t2 = time.perf_counter()
        touching = is_touching(d, self.touching_pairs)
        currents = (self._current(0, act_left, left), self._current(1, act_right, right))
        self.log.motors(
            st.step, now, (float(d.ctrl[motor_left]), float(d.ctrl[motor_right])), currents, (left, right), st.setpoints
        )
        st.step += 1
        st.timing.control_s += t1 - t0
        st.timing.physics_s += t2 - t1
        st.timing.log_s += time.perf_counter() - t2
        return touching

    def _current(self, wheel: int, act: int, speed: float) -> float:
        """Armature current (A): MuJoCo's state with inductance (eq. 11), else eq. 12's (V - K_t phi_dot) / R_a."""
        if act >= 0:
            return float(self.data.act[act])
        motor = self.wheel_loops[wheel].motor
        voltage = float(self.data.ctrl[self.ids.motors[wheel]])
        return (voltage - motor.torque_constant * speed) / motor.resistance

    def _outcome(self, reached: bool, collision: bool, wall: float) -> Outcome:
        st = self.state
        return Outcome(
            reached_goal=reached and not collision,
            collision=collision,
            timed_out=not reached and not collision,
            sim_time_s=float(self.data.time),
            wall_time_s=wall,
            steps=st.step,
            final_pose=true_pose(self.data, self.ids),
            cross_track=np.array(st.cross_track),
            frames=st.frames,
            detected=st.detected,
            estimate_errors=np.array(st.estimate_errors).reshape(-1, 2),
            timing=st.timing,
            last_frame=st.last_frame,
            driven=np.array(st.driven),
        )


@dataclass
class _RunState:
    """What changes over one run of the loop."""

    last_angles: tuple[float, float]
    last_odometry: float = 0.0
    estimate: np.ndarray | None = None
    setpoints: tuple[float, float] = (0.0, 0.0)
    next_frame: float = 0.0
    step: int = 0
    frames: int = 0
    detected: int = 0
    path_hint: int = 0
    cross_track: list = field(default_factory=list)
    estimate_errors: list = field(default_factory=list)
    driven: list = field(default_factory=list)
    timing: Timing = field(default_factory=Timing)
    last_frame: np.ndarray | None = None


def _report(sim_time: float, real_time_factor: float, phase: Phase) -> None:
    sys.stderr.write(f"\r  sim {sim_time:6.2f} s  {real_time_factor:5.1f}x real time  {phase.value:<6}")
    sys.stderr.flush()
