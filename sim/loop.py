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
from sim.camera import OverheadCamera, pinhole_model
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


def is_touching(data: mujoco.MjData, robot: np.ndarray, obstacle: np.ndarray) -> bool:
    """Whether any robot geom touches any obstacle geom in the current contacts."""
    if data.ncon == 0:
        return False
    pairs = data.contact.geom
    return bool(np.any((robot[pairs[:, 0]] & obstacle[pairs[:, 1]]) | (robot[pairs[:, 1]] & obstacle[pairs[:, 0]])))


class ClosedLoop:
    """One run of a scenario's world tracking a plan."""

    def __init__(self, scenario: Scenario, model: mujoco.MjModel, robot: RobotParams, plan: Plan, log: RunLog) -> None:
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
        self.pinhole = pinhole_model(model, self.data, camera.width, camera.height)
        self.detector = TagDetector(self.pinhole, scenario.robot.tag, robot.plate_height, DetectorConfig())
        self.tracker = PoseTracker(EstimatorConfig(), max_gap_s=5.0 / camera.fps)
        self.controller = PathController(scenario.controller, plan.path, scenario.goal.theta)
        motors = [motor_params(model, a) for a in self.ids.motors]
        self.wheel_loops = [WheelSpeedPI(WheelControlConfig(), m) for m in motors]  # (left, right)
        self.max_wheel_speed = WHEEL_SPEED_MARGIN * min(m.no_load_speed(m.supply_voltage) for m in motors)
        self.robot_geoms = np.zeros(model.ngeom, dtype=bool)
        self.robot_geoms[self.ids.geoms] = True
        self.obstacle_geoms = np.zeros(model.ngeom, dtype=bool)
        self.obstacle_geoms[obstacle_geoms(model)] = True

    def wheel_setpoints(self, v: float, omega: float) -> tuple[float, float]:
        """(left, right) wheel speeds for (v, omega), scaled down together to stay under the wheel limit."""
        right, left = wheel_speeds(v, omega, self.robot.wheel_radius, self.robot.half_track)
        scale = max(abs(left), abs(right)) / self.max_wheel_speed
        if scale > 1.0:
            left, right = left / scale, right / scale
        return left, right

    def run(self, progress: bool) -> Outcome:
        m, d, ids, log = self.model, self.data, self.ids, self.log
        dt = m.opt.timestep
        timing = Timing()
        frame_period = 1.0 / self.scenario.camera.fps
        control_every = max(1, round(1.0 / (self.scenario.controller.rate_hz * dt)))
        timeout = self.scenario.sim.timeout_base_s + self.scenario.sim.timeout_per_m_s * self.plan.length
        enc_left, enc_right = ids.encoders
        spd_left, spd_right = ids.wheel_speeds
        act_left, act_right = ids.motor_act
        motor_left, motor_right = ids.motors
        estimate = None
        last_angles, last_odometry = (d.sensordata[enc_left], d.sensordata[enc_right]), 0.0
        setpoints = (0.0, 0.0)
        next_frame, step, frames, detected = 0.0, 0, 0, 0
        cross_track, estimate_errors, driven = [], [], []
        collision = reached = False
        path_hint = 0
        last_frame = None
        started = last_report = time.perf_counter()
        while True:
            now = d.time
            if now + 1e-9 >= next_frame:
                next_frame += frame_period
                frames += 1
                t0 = time.perf_counter()
                rgb = self.camera.render(d)
                t1 = time.perf_counter()
                gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
                found = self.detector.detect(gray, None if estimate is None else estimate)
                t2 = time.perf_counter()
                timing.render_s += t1 - t0
                timing.detect_s += t2 - t1
                truth = true_pose(d, ids)
                if found is not None:
                    detected += 1
                    # The decoded pose is the estimate as of now; odometry continues from here.
                    estimate = found.pose.copy()
                    last_angles, last_odometry = (d.sensordata[enc_left], d.sensordata[enc_right]), now
                    self.tracker.update(now, found.pose)
                    error = (math.hypot(*(found.pose[:2] - truth[:2])), wrap(found.pose[2] - truth[2]))
                    estimate_errors.append(error)
                    log.pose("/world/robot/estimated", "/world/trail/estimated", step, now, found.pose)
                    log.errors_estimate(step, now, error[0], math.degrees(error[1]))
                log.frame(step, now, rgb, None if found is None else found.corners)
                log.pose("/world/robot/true", "/world/trail/true", step, now, truth)
                timing.log_s += time.perf_counter() - t2
                last_frame = rgb
            if step % control_every == 0:
                t0 = time.perf_counter()
                angles = (d.sensordata[enc_left], d.sensordata[enc_right])
                if estimate is not None:
                    # Dead-reckon from the encoders since the last estimate (a decoded frame or the last step).
                    span = now - last_odometry
                    if span > 0:
                        v_odo, w_odo = body_velocity(
                            (angles[1] - last_angles[1]) / span,
                            (angles[0] - last_angles[0]) / span,
                            self.robot.wheel_radius,
                            self.robot.half_track,
                        )
                        estimate = integrate_odometry(estimate, v_odo, w_odo, span)
                    v, omega = self.controller.step(estimate, control_every * dt)
                    setpoints = self.wheel_setpoints(v, omega)
                last_angles, last_odometry = angles, now
                truth = true_pose(d, ids)
                driven.append(truth[:2].copy())
                if self.controller.phase is Phase.TRACK:
                    path_hint, _, e_y, e_theta, _ = path_errors(self.controller.path, truth, path_hint)
                    cross_track.append(e_y)
                    log.errors_tracking(step, now, e_y, math.degrees(e_theta))
                timing.control_s += time.perf_counter() - t0
                if self.controller.phase is Phase.DONE:
                    velocity = true_velocity(d, ids)
                    if math.hypot(velocity[0], velocity[1]) < STOPPED_SPEED and abs(velocity[2]) < STOPPED_YAW:
                        reached = True
                        break
            t0 = time.perf_counter()
            speed_left, speed_right = d.sensordata[spd_left], d.sensordata[spd_right]
            d.ctrl[motor_left] = self.wheel_loops[0].step(setpoints[0], speed_left, dt)
            d.ctrl[motor_right] = self.wheel_loops[1].step(setpoints[1], speed_right, dt)
            t1 = time.perf_counter()
            mujoco.mj_step(m, d)
            t2 = time.perf_counter()
            timing.control_s += t1 - t0
            timing.physics_s += t2 - t1
            if is_touching(d, self.robot_geoms, self.obstacle_geoms):
                collision = True
                break
            log.motors(
                step,
                now,
                (float(d.ctrl[motor_left]), float(d.ctrl[motor_right])),
                (
                    float(d.act[act_left]) if act_left >= 0 else math.nan,
                    float(d.act[act_right]) if act_right >= 0 else math.nan,
                ),
                (float(speed_left), float(speed_right)),
                setpoints,
            )
            timing.log_s += time.perf_counter() - t2
            step += 1
            if d.time > timeout:
                break
            if progress and time.perf_counter() - last_report > 0.5:
                last_report = time.perf_counter()
                rtf = d.time / (last_report - started)
                sys.stderr.write(f"\r  sim {d.time:6.2f} s  {rtf:5.1f}x real time  {self.controller.phase.value:<6}")
                sys.stderr.flush()
        wall = time.perf_counter() - started
        if progress:
            sys.stderr.write("\r" + " " * 60 + "\r")
        t0 = time.perf_counter()
        log.close()  # the frames still encoding, and the last buffered second
        timing.log_s += time.perf_counter() - t0
        return Outcome(
            reached_goal=reached and not collision,
            collision=collision,
            timed_out=not reached and not collision,
            sim_time_s=float(d.time),
            wall_time_s=wall,
            steps=step,
            final_pose=true_pose(d, ids),
            cross_track=np.array(cross_track),
            frames=frames,
            detected=detected,
            estimate_errors=np.array(estimate_errors).reshape(-1, 2),
            timing=timing,
            last_frame=last_frame,
            driven=np.array(driven),
        )
