"""One robot's frames: each frame handed to the capture when it is due (what the shutter sees over its exposure, the
estimate's prediction for its window, whether it is lost or recorded whole), then settled in order (scored against
the truth and logged), and its decoded pose handed to the estimator once the camera's latency has passed."""

import bisect
import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from planner.geometry import wrap_angle
from sim.camera.noise import FrameDropout
from sim.control.frame_velocity import PoseTracker
from sim.loop.capture import FrameJob, FrameResult
from sim.loop.transport import Ticket
from sim.world.motion import there as mocap_there
from sim.world.state import true_pose, true_velocity

# Motion blur: renders over an exposure are spaced so that the tag moves at most this far (px) between two.
BLUR_STEP_PX, MAX_EXPOSURE_RENDERS = 0.5, 8
# The control steps back over which the truth is interpolated for an exposure.
HISTORY_STEPS = 20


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


class LaneFrames:
    """A lane's frames over a run, and what they counted: taken, decoded, read as a window, the decoded poses'
    errors against the truth, the last frame recorded whole."""

    def __init__(self, lane) -> None:
        """lane: the sim/loop/lane.py Lane this belongs to (it imports this module, so the type is not named)."""
        self.lane = lane
        c = lane.scenario.camera
        self.fps, self.latency = c.fps, c.latency_s
        # Frames handed to the capture and not yet settled, in order; and those that reached the decoder, found or
        # not, on their way to the estimator: [arrival time, frame, (time, encoder angles) once due].
        self.queue: deque[_Frame] = deque()
        self.in_flight: deque[list] = deque()
        self.pinhole = lane.camera.truth  # for scoring, the recording and the figure; never for decoding
        self.plate_m_to_px = self.pinhole.pixels_per_m(lane.robot.plate_height)
        # How far the plate's corners are from the axle centre: a turn moves them by this times the angle.
        self.tag_reach_m = lane.scenario.robot.tag.plate_side_m / math.sqrt(2)
        self.tag_id = lane.scenario.robot.tag.id
        self.reset(0)

    def reset(self, seed: int) -> None:
        """A run's start: nothing in flight (a run stopped early leaves no frame behind), nothing counted."""
        s = self.lane.scenario
        self.settle_all()
        self.in_flight.clear()
        self.dropout = FrameDropout(s.camera.dropout, s.camera.dropout_burst_frames, np.random.default_rng([seed, 2]))
        self.tracker = PoseTracker(s.estimator, max_gap_s=5.0 / s.camera.fps)
        self.next_frame = self.next_record = 0.0
        self.frames = self.detected = self.windows = 0
        self.estimate_errors: list[tuple[float, float]] = []
        self.last_frame: np.ndarray | None = None

    def arrivals(self) -> None:
        """What each physics step begins with: the frame that is due handed to the capture, and the poses whose
        latency has passed stamped for the estimator."""
        now = self.lane.data.time
        if now + 1e-9 >= self.next_frame:
            self.deliver()  # the frame's window is placed by the estimate with every pose already due
            self.take()
        in_flight = self.in_flight
        if in_flight and in_flight[-1][2] is None and in_flight[0][0] <= now + 1e-9:
            self.mark_due()

    def mark_due(self) -> None:
        """Stamp the frames whose latency has passed with now and the encoders: the estimator takes them so."""
        now = self.lane.data.time
        angles = None
        for entry in self.in_flight:
            if entry[0] > now + 1e-9:
                break
            if entry[2] is None:
                angles = angles or self.lane.encoder_angles()
                entry[2] = (now, angles)

    def deliver(self) -> None:
        """Hand the estimator every decoded pose that is due, stamped with its exposure time, at the time and
        encoder angles of its arrival; the frame sinks see every frame that reached the decoder, found or not."""
        lane = self.lane
        while self.in_flight and self.in_flight[0][2] is not None:
            _, frame, (arrival, angles) = self.in_flight.popleft()
            result = self.settle(frame)
            if result.found is not None:
                lane.estimator.camera(frame.exposed, result.found.pose.copy(), arrival, angles)
                lane.log.arrival(frame.step, arrival, frame.exposed)
            tags = {} if result.found is None else {self.tag_id: result.found.corners}
            for sink in lane.frame_sinks:
                sink.frame(frame.exposed, tags)

    def take(self) -> None:
        """Hand a frame to the capture: what the shutter sees (the state now, the robot over the exposure), the
        estimate's prediction, and whether the frame is lost or recorded whole; keep what it is scored against."""
        lane = self.lane
        d, c, step = lane.data, lane.scenario.camera, lane.state.step
        self.next_frame += 1.0 / c.fps
        self.frames += 1
        exposure = c.exposure_s
        now, exposed = d.time, d.time - exposure / 2
        lost = self.dropout.next_lost() or c.occlusion_start_s <= exposed < c.occlusion_start_s + c.occlusion_s
        record = now + 1e-9 >= self.next_record
        if record:
            self.next_record += 1.0 / min(c.record_fps, c.fps)
            record = lane.records_frames  # a fleet's frames are recorded whole by its first robot's lane alone
        if record and lane.moving is not None and lane.moving.movers.any and lane.recording:
            where = d.mocap_pos
            rows = lane.mover_rows
            lane.log.movers(
                step,
                now,
                rows,
                mocap_there(where[:, 2]),
                where[:, :2],
                lane.obstacle_radii[rows],
                lane.scenario.sim.obstacle_height,
            )
        predicted = lane.estimator.pose
        at_exposure = self.true_poses_at(np.array([exposed]))[0] if exposure > 0 else None
        job = FrameJob(
            qpos=d.qpos.copy(),
            exposure_poses=self.exposure_poses(exposure) if exposure > 0 else np.zeros((0, 3)),
            still_pose=at_exposure if record else None,
            predicted=None if predicted is None else predicted.copy(),
            lost=lost,
            record=record,
            recording=lane.frames_logged,
            encode_full=not lane.capture_inline,
            mocap=None if lane.moving is None else d.mocap_pos.copy(),
        )
        now_pose = true_pose(d, lane.ids)
        frame = _Frame(
            lane.capture.submit(job),
            step,
            now,
            exposed,
            now_pose if at_exposure is None else at_exposure,
            true_velocity(d, lane.ids),
            now_pose,
            record,
        )
        self.queue.append(frame)
        if not lost:
            self.in_flight.append([now + c.latency_s, frame, None])
            if c.latency_s == 0.0:
                self.mark_due()

    def settle(self, frame: _Frame) -> FrameResult:
        """The frame's capture, waited for, and every frame's before it: scored against the truth and logged."""
        while self.queue and frame.result is None:
            self.score(self.queue.popleft())
        return frame.result

    def settle_all(self) -> None:
        """Every frame handed to the capture, waited for, scored and logged."""
        while self.queue:
            self.score(self.queue.popleft())

    def score(self, frame: _Frame) -> None:
        """A captured frame into the run: its timing, its pose against the truth, the recording."""
        lane = self.lane
        log, timing = lane.log, lane.state.timing
        result = frame.result = frame.ticket.result()
        timing.render_s += result.render_s
        timing.detect_s += result.detect_s
        t0 = time.perf_counter()
        step, now, found = frame.step, frame.now, result.found
        if found is not None:
            self.detected += 1
            moving = self.tracker.update(now, found.pose)
            velocity, truth = frame.velocity, frame.truth
            true_speed = velocity[0] * math.cos(truth[2]) + velocity[1] * math.sin(truth[2])
            error = (math.hypot(*(found.pose[:2] - truth[:2])), wrap_angle(found.pose[2] - truth[2]))
            self.estimate_errors.append(error)
            log.velocity(step, now, (moving.speed, moving.yaw_rate), (true_speed, velocity[2]))
            log.decoded(step, now, found.pose)
            log.errors_estimate(step, now, error[0], math.degrees(error[1]))
        if result.read is not None:
            self.windows += 1
            window = result.window
            log.window(step, now, result.read, self.pinhole.K, (window.x0, window.y0), result.read_jpeg)
        # The recording shows what the decoder saw: the degraded grey frame whenever the camera is not ideal.
        seen = delivered = None
        if frame.record and result.full is not None:
            seen = result.full[0] if lane.optics_ideal else result.full[1]
            delivered = result.full[1]
            self.last_frame = result.full[0]
        log.frame(step, now, seen, None if found is None else found.corners, delivered, result.full_jpeg)
        log.truth(step, now, frame.true_pose)
        # The window's JPEG is the log's work wherever it was done; on the loop's thread where the capture is inline.
        timing.log_s += time.perf_counter() - t0 + (result.encode_s if lane.capture_inline else 0.0)

    def exposure_poses(self, exposure: float) -> np.ndarray:
        """The robot's true poses (k, 3) at the instants rendered over an exposure ending now: as many as keep the
        tag's motion between two of them under BLUR_STEP_PX (1 for a robot at rest, at most MAX_EXPOSURE_RENDERS)."""
        now = self.lane.data.time
        ends = self.true_poses_at(np.array([now - exposure, now]))
        travel_m = (
            math.hypot(*(ends[1, :2] - ends[0, :2])) + abs(wrap_angle(ends[1, 2] - ends[0, 2])) * self.tag_reach_m
        )
        travel_px = travel_m * self.plate_m_to_px
        count = int(min(max(math.ceil(travel_px / BLUR_STEP_PX), 1), MAX_EXPOSURE_RENDERS))
        return self.true_poses_at(now - exposure + exposure * (np.arange(count) + 0.5) / count)

    def true_poses_at(self, instants: np.ndarray) -> np.ndarray:
        """MuJoCo's poses (k, 3) at recent times (k,), interpolated between the control steps recorded (and now)
        along the shorter turn; held at the ends."""
        lane = self.lane
        st = lane.state
        times = st.times[-HISTORY_STEPS:] + [lane.data.time]
        poses = st.true_poses[-HISTORY_STEPS:] + [true_pose(lane.data, lane.ids)]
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
