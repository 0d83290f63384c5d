"""The run's Rerun recording: one log_<thing> per concept on an explicit RecordingStream, entity paths as in the contract.

Timelines: `step` (physics steps) and `sim_time` on everything logged during the run, `pso_iter`
for the planner; no wall-clock timeline, so the same scenario and seed give the same content.
High-rate scalars are buffered and sent as columns; camera frames go out as JPEG.
"""

import math
import uuid
from collections import defaultdict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from sim.camera.jpeg import encode_jpeg
from sim.outputs.log import Event

APPLICATION = "diffbot"
# A fleet's own series: the gap between its two closest robots (m).
SEPARATION = "/fleet/separation"
# Buffered series are sent every 30 s of sim time at 2 ms (each send costs the loop its columns' conversion: few,
# large chunks), the trails as they stand every 3 s, encoded frames in batches of 5 s at 30 Hz.
SCALAR_FLUSH_STEPS = 15000
TRAIL_STEPS = 2500
# The trails are drawn this high over the floor (m).
TRAIL_HEIGHT = 0.005
IMAGE_BATCH = 150
THREAD_ENCODE_PIXELS = 100_000  # frames of at least this many pixels are encoded on a thread of their own

OBSTACLE_COLOUR = (38, 89, 204)
PLAN_COLOUR = (20, 20, 20)
# The robot's three poses: MuJoCo's truth, the decoded tag, the estimate the controller used. Each is drawn under
# /world/robot/<name> and trails under /world/trail/<name>, in its colour.
ROBOT_COLOURS = {"true": (40, 170, 60), "estimated": (230, 120, 20), "fused": (200, 40, 200)}


def blueprint(robots: tuple[str, ...] = ()) -> rrb.Blueprint:
    """The default layout: the world in 3-D, the camera's view, motors, errors and PSO convergence (on `pso_iter`),
    opening on the `sim_time` timeline; a fleet's (robots: their names) has a motors view per robot instead of the
    left and right ones, and the gap between the two closest robots."""
    if robots:
        series = [
            *(rrb.TimeSeriesView(name=f"{name} motors", origin=f"/motors/{name}") for name in robots),
            rrb.TimeSeriesView(name="Errors", origin="/errors"),
            rrb.TimeSeriesView(name="Separation", origin="/fleet"),
        ]
    else:
        series = [
            rrb.TimeSeriesView(name="Left motor", origin="/motors/left"),
            rrb.TimeSeriesView(name="Right motor", origin="/motors/right"),
            rrb.TimeSeriesView(name="Errors", origin="/errors"),
            rrb.TimeSeriesView(name="Estimate", origin="/estimate"),
            rrb.TimeSeriesView(name="PSO convergence", origin="/planner/pso/gbest_cost"),
        ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="World", origin="/world"),
                rrb.Spatial2DView(name="Overhead camera", origin="/world/camera/image"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(*series, rrb.TextLogView(name="Replans and safety stops", origin="/events")),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=False,
    )


def open_recording(
    scenario: str, seed: int, robots: tuple[str, ...] = ()
) -> tuple[rr.RecordingStream, rr.MemoryRecording]:
    """A recording held in memory with its default blueprint, its id derived from scenario and seed so reruns
    compare equal.

    Memory, not Rerun's file sink: the sink blocks for ever on a full disk, while bytes written from Python
    fail with an error the run can report (close_recording gives them)."""
    recording_id = uuid.uuid5(uuid.NAMESPACE_URL, f"diffbot/{scenario}/{seed}")
    rec = rr.RecordingStream(APPLICATION, recording_id=recording_id, send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    memory = rec.memory_recording()
    rr.send_blueprint(blueprint(robots), make_active=True, make_default=True, recording=rec)
    rec.send_recording_name(f"{scenario} (seed {seed})")
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec, memory


def close_recording(rec: rr.RecordingStream, memory: rr.MemoryRecording) -> bytes:
    """Flush the recording and give the whole .rrd file's bytes, footer included, whatever ended the run."""
    rec.flush()
    data = memory.drain_as_bytes()
    rec.disconnect()
    return data


def log_world(rec: rr.RecordingStream, arena: tuple[float, float], obstacles: np.ndarray, height: float) -> None:
    """Arena floor outline and obstacles as cylinders, static. obstacles: (n, 3) of x, y, radius."""
    sx, sy = arena
    outline = [[0, 0, 0], [sx, 0, 0], [sx, sy, 0], [0, sy, 0], [0, 0, 0]]
    rec.log("/world/arena", rr.LineStrips3D([outline], colors=[(120, 120, 120)]), static=True)
    floor = rr.Boxes3D(centers=[[sx / 2, sy / 2, -0.001]], half_sizes=[[sx / 2, sy / 2, 0.001]], colors=[(82, 87, 92)])
    rec.log("/world/arena/floor", floor, static=True)
    if len(obstacles):
        rec.log(
            "/world/obstacles",
            rr.Cylinders3D(
                lengths=np.full(len(obstacles), height),
                radii=obstacles[:, 2],
                centers=np.column_stack([obstacles[:, :2], np.full(len(obstacles), height / 2)]),
                colors=[OBSTACLE_COLOUR],
            ),
            static=True,
        )
    else:
        rec.log("/world/obstacles", rr.Cylinders3D(lengths=[], radii=[], centers=np.zeros((0, 3))), static=True)


def plan_strip(path: np.ndarray) -> rr.LineStrips3D:
    """A path as the recording draws it: a line a centimetre over the floor."""
    return rr.LineStrips3D([np.column_stack([path, np.full(len(path), 0.01)])], colors=[PLAN_COLOUR], radii=[0.006])


def log_plan(
    rec: rr.RecordingStream,
    path: np.ndarray,
    start: np.ndarray,
    goal: np.ndarray,
    static: bool = True,
    entity: str = "/world/plan",
) -> None:
    """The planned path as a line a centimetre over the floor, with start and goal, static; in a world that moves
    (static False) the first of the plan's versions, at t = 0, each replan's following at its own time. (entity: a
    fleet's robot's own, EntityPaths.plan.)"""
    if static:
        rec.log(entity, plan_strip(path), static=True)
    else:
        rec.set_time("step", sequence=0)
        rec.set_time("sim_time", duration=0)
        rec.log(entity, plan_strip(path))
    rec.log(
        f"{entity}/endpoints",
        rr.Points3D(
            [[*start, 0.01], [*goal, 0.01]],
            labels=["start", "goal"],
            colors=[(30, 60, 220), (220, 40, 40)],
            radii=[0.03],
        ),
        static=True,
    )


def log_pso(rec: rr.RecordingStream, cost_history: np.ndarray, swarm: np.ndarray, root: str = "/planner/pso") -> None:
    """gbest cost per iteration, and every particle's polyline per iteration of the last swarm, on `pso_iter` (root:
    a fleet's robot's own, /planner/<name>/pso)."""
    iterations = np.arange(len(cost_history))
    rr.send_columns(
        f"{root}/gbest_cost",
        indexes=[rr.TimeColumn("pso_iter", sequence=iterations)],
        columns=rr.Scalars.columns(scalars=cost_history),
        recording=rec,
    )
    for k, polylines in enumerate(swarm):
        rec.set_time("pso_iter", sequence=k)
        strips = [np.column_stack([p, np.full(len(p), 0.02)]) for p in polylines]
        rec.log(f"{root}/particles", rr.LineStrips3D(strips, radii=[0.002], colors=[(150, 150, 220, 120)]))
    rec.reset_time()


def log_camera(
    rec: rr.RecordingStream, K: np.ndarray, width: int, height: int, rotation: np.ndarray, position: np.ndarray
) -> None:
    """The camera's pose and pinhole (OpenCV axes: x right, y down, z forward), static."""
    rec.log("/world/camera", rr.Transform3D(translation=position, mat3x3=rotation.T), static=True)
    rec.log(
        "/world/camera/image",
        rr.Pinhole(
            image_from_camera=K, resolution=[width, height], camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3
        ),
        static=True,
    )


def log_robot_shapes(rec: rr.RecordingStream, plate_side: float, root: str = "/world/robot") -> None:
    """The robot drawn under each of its pose entities, in that pose's colour: the plate and an arrow along the
    heading, static (root: a fleet's robot's own, EntityPaths.robot)."""
    half = plate_side / 2
    for name, colour in ROBOT_COLOURS.items():
        rec.log(
            f"{root}/{name}/body",
            rr.Boxes3D(centers=[[0, 0, 0.07]], half_sizes=[[half, half, 0.035]], colors=[colour]),
            static=True,
        )
        rec.log(
            f"{root}/{name}/heading",
            rr.Arrows3D(origins=[[0, 0, 0.11]], vectors=[[half * 1.5, 0, 0]], colors=[colour]),
            static=True,
        )


def position_spread(covariance: np.ndarray | None) -> float | None:
    """The 1-sigma position uncertainty (m) of a pose covariance (3, 3): the root of its position block's larger
    eigenvalue (written out for the 2 x 2 block); None without one."""
    if covariance is None:
        return None
    (a, b), (_, c) = covariance[:2, :2].tolist()
    return math.sqrt(0.5 * (a + c) + math.hypot(0.5 * (a - c), b))


def nanoseconds(seconds):
    """Sim time as whole nanoseconds, rounded, so rows logged one by one and in columns share timestamps."""
    return np.round(np.asarray(seconds, dtype=float) * 1e9).astype("timedelta64[ns]")


@dataclass(frozen=True)
class EntityPaths:
    """Where one robot's entities are: a robot alone has the contract's paths (/world/robot/..., /motors/left/...); a
    fleet's robot has its own under its name (/world/robots/<name>/..., /motors/<name>/left/..., /errors/<name>/...)."""

    robot: str  # its poses: <robot>/true, /estimated, /fused
    trail: str
    plan: str
    motors: str
    errors: str
    estimate: str
    camera: str  # what the decoder made of each frame: <camera>/detected, /events
    window: str  # the window the decoder read, under a pinhole of its own
    tag: str  # the decoded tag's outline in the camera's image
    events: str  # what /events/... becomes

    @classmethod
    def of(cls, name: str | None) -> "EntityPaths":
        if name is None:
            return cls(
                robot="/world/robot",
                trail="/world/trail",
                plan="/world/plan",
                motors="/motors",
                errors="/errors",
                estimate="/estimate",
                camera="/camera",
                window="/world/camera/window",
                tag="/world/camera/image/tag",
                events="/events",
                pso="/planner/pso",
            )
        return cls(
            robot=f"/world/robots/{name}",
            trail=f"/world/robots/{name}/trail",
            plan=f"/world/robots/{name}/plan",
            motors=f"/motors/{name}",
            errors=f"/errors/{name}",
            estimate=f"/estimate/{name}",
            camera=f"/camera/{name}",
            window=f"/world/camera/windows/{name}",
            tag=f"/world/camera/image/tags/{name}",
            events=f"/events/{name}",
            pso=f"/planner/{name}/pso",
        )

    pso: str  # the planner's swarm and cost history

    def event(self, kind: Event) -> str:
        """The entity of one kind of event (a replan, a safety stop) as this robot logs it."""
        return f"{self.events}/{kind.value}"


class RunLog:
    """Per-run logging state: series, poses and tag outlines are buffered and sent as columns every
    SCALAR_FLUSH_STEPS physics steps (and at close), the trails every TRAIL_STEPS, frames JPEG-encoded as they
    come and sent in batches of IMAGE_BATCH.

    Small frames are encoded on the loop's own thread: a 96 x 96 window takes 35 us there, against 230-300 us
    handed to an encoder thread and waited back for the GIL. A full frame (0.55 ms at 640 x 480) goes to an
    encoder thread, where the encoding (cv2 releases the GIL) overlaps the loop. Every row carries explicit
    times, so the order in which rows are sent does not matter.
    """

    motors_logged = True  # the motors at every physics step, under /motors
    control_logged = False  # the control step's truth, command and wheels are the bag's (below)

    def __init__(
        self,
        rec: rr.RecordingStream,
        jpeg_quality: int = 90,
        raw_images: bool = False,
        tag_id: int = 0,
        robot: str | None = None,
    ) -> None:
        """robot: a fleet's robot by name, whose entities are its own (EntityPaths); None: the robot alone."""
        self.rec = rec
        self.paths = EntityPaths.of(robot)
        self.tag_label = f"tag {tag_id}" if robot is None else f"{robot} (tag {tag_id})"
        self.jpeg_quality = jpeg_quality
        self.raw_images = raw_images
        # Scalar series in groups logged together: (their entities) -> (step, time, a value each) rows.
        self.series: dict[tuple[str, ...], list[tuple]] = defaultdict(list)
        # Poses by entity: (step, time, x, y, theta) rows.
        self.poses: dict[str, list[tuple]] = defaultdict(list)
        p = self.paths
        self.entities = SimpleNamespace(
            detected=(f"{p.camera}/detected",),
            pose_error=(f"{p.errors}/pose_position", f"{p.errors}/pose_heading"),
            velocity=tuple(f"{p.estimate}/{name}" for name in ("speed", "yaw_rate", "true_speed", "true_yaw_rate")),
            fused_std=(f"{p.estimate}/fused_position_std",),
            age=(f"{p.estimate}/measurement_age",),
            tracking=(f"{p.errors}/cross_track", f"{p.errors}/heading"),
            separation=(SEPARATION,),
            true=f"{p.robot}/true",
            estimated=f"{p.robot}/estimated",
            fused=f"{p.robot}/fused",
        )
        self.tags: tuple[list[int], list[float], list[np.ndarray]] = ([], [], [])
        self.trails: dict[str, tuple[list[float], list[float]]] = defaultdict(lambda: ([], []))  # x and y (m)
        # The trails are stamped at the newest true pose; they are logged again only once it has moved on.
        self.trail_stamp: tuple[int, float] | None = None
        self.trails_at: tuple[int, float] | None = None
        # Blocks of (step, time, 8 values) rows, one per wheel-control step, and the rows since the trails were logged.
        self.motor_rows: list[np.ndarray] = []
        self.motor_count = self.trail_count = 0
        self.encoded: list[tuple[str, int, float, bytes | Future]] = []  # (entity, step, time, JPEG) not yet sent
        self.encoder: ThreadPoolExecutor | None = None  # for full frames, made when the first comes
        self.window_at: tuple | None = None
        self.window_pinholes: tuple[list[int], list[float], list[tuple]] = ([], [], [])  # (K, (w, h)) as it moved

    def _row(self, entities: tuple[str, ...], step: int, time: float, *values: float) -> None:
        """One row of a group of scalar series logged together: a value for each of `entities`."""
        self.series[entities].append((step, time, *values))

    def motors(self, steps, times, volts, currents, speeds, setpoints) -> None:
        """Both motors at each wheel-control step of a control period: steps (n,), times (n,), and (n, 2) arrays of
        (left, right) voltage (V), current (A), speed and setpoint (rad/s)."""
        self.motor_rows.append(np.column_stack([steps, times, volts, currents, speeds, setpoints]))
        self.motor_count += len(steps)
        self.trail_count += len(steps)
        if self.motor_count >= SCALAR_FLUSH_STEPS:
            self.flush()
        elif self.trail_count >= TRAIL_STEPS:
            self.trail_count = 0
            self._log_trails()

    def truth(self, step: int, time: float, pose: np.ndarray) -> None:
        """MuJoCo's pose of the robot at a frame (m, rad)."""
        self._pose("true", self.entities.true, step, time, pose)
        self.trail_stamp = step, time

    def decoded(self, step: int, time: float, pose: np.ndarray) -> None:
        """The pose the decoder read off a frame (m, rad)."""
        self._pose("estimated", self.entities.estimated, step, time, pose)

    def _pose(self, name: str, entity: str, step: int, time: float, pose: np.ndarray) -> None:
        """One of the robot's poses (ROBOT_COLOURS' names) under its entity, and a point of its trail."""
        x, y, theta = pose.tolist()
        self.poses[entity].append((step, time, x, y, theta))
        xs, ys = self.trails[name]
        xs.append(x)
        ys.append(y)

    def frame(
        self,
        step: int,
        time: float,
        image: np.ndarray | None,
        corners: np.ndarray | None,
        decoded=None,
        jpeg: bytes | None = None,
    ) -> None:
        """One camera frame: the full image (RGB, or grey as the decoder saw it) under the pinhole when one is
        recorded (image None: not this frame), and every frame the decoded tag outline, or a miss marked. (decoded:
        the grey frame the camera delivered, even from an ideal one, for the bag; jpeg: the image encoded already,
        by the capture.)"""
        if image is not None:
            self._image("/world/camera/image", step, time, image, jpeg)
        if corners is not None:
            steps, times, strips = self.tags
            steps.append(step)
            times.append(time)
            strips.append(np.vstack([corners, corners[:1]]))
        else:
            self._at(step, time)
            self.rec.log(f"{self.paths.camera}/events", rr.TextLog("tag not decoded", level=rr.TextLogLevel.WARN))
        self._row(self.entities.detected, step, time, 0.0 if corners is None else 1.0)

    def window(
        self,
        step: int,
        time: float,
        gray: np.ndarray,
        K: np.ndarray,
        offset: tuple[int, int],
        jpeg: bytes | None = None,
    ) -> None:
        """The window the decoder read, under a pinhole whose principal point is moved by the window's offset:
        the camera's own image plane, so it lies where it was read in the full image (jpeg: it encoded already, at
        the recording's quality, by the capture)."""
        height, width = gray.shape
        if (offset, (width, height)) != self.window_at:  # the pinhole is logged again only when the window moves
            self.window_at = offset, (width, height)
            K_window = K.copy()
            K_window[:2, 2] -= offset
            steps, times, pinholes = self.window_pinholes
            steps.append(step)
            times.append(time)
            pinholes.append((K_window, (width, height)))
        self._image(self.paths.window, step, time, gray, jpeg)

    def _image(self, entity: str, step: int, time: float, image: np.ndarray, encoded: bytes | None = None) -> None:
        """An RGB (H, W, 3) or grey (H, W) image at (step, time) (encoded: its JPEG, made already)."""
        if self.raw_images:
            self._at(step, time)
            self.rec.log(entity, rr.Image(image, color_model="L" if image.ndim == 2 else "RGB"))
            return
        if encoded is not None:
            jpeg = encoded
        elif image.shape[0] * image.shape[1] < THREAD_ENCODE_PIXELS:
            jpeg = encode_jpeg(image, self.jpeg_quality)
        else:
            if self.encoder is None:
                self.encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="jpeg")
            jpeg = self.encoder.submit(encode_jpeg, image, self.jpeg_quality)  # the frame is the capture's no more
        self.encoded.append((entity, step, time, jpeg))
        if len(self.encoded) >= IMAGE_BATCH:
            self._send_images()

    def errors_estimate(self, step: int, time: float, position: float, heading_deg: float) -> None:
        """The decoded pose against the truth: position (m) and heading (deg)."""
        self._row(self.entities.pose_error, step, time, position, heading_deg)

    def velocity(self, step: int, time: float, estimated: tuple[float, float], true: tuple[float, float]) -> None:
        """Forward speed (m/s) and yaw rate (rad/s) from successive frames, beside the truth."""
        self._row(self.entities.velocity, step, time, *estimated, *true)

    def fused(self, step: int, time: float, pose: np.ndarray, covariance: np.ndarray | None, twist: tuple) -> None:
        """The estimate the controller uses (m, rad) and, from a filter, its 1-sigma position uncertainty (m) from
        its covariance (3, 3); the odometry's twist is the bag's."""
        self._pose("fused", self.entities.fused, step, time, pose)
        position_std = position_spread(covariance)
        if position_std is not None:
            self._row(self.entities.fused_std, step, time, position_std)

    def tick(self, *args) -> None:
        """A control step begins: the recording's timelines need no tick (this is the bag's /clock)."""

    def ground_truth(self, *args) -> None:
        """MuJoCo's pose at each control step: the recording has it at each frame (truth), this is the bag's."""

    def command(self, *args) -> None:
        """The wheels' command as (v, omega): the recording has the setpoints under /motors, this is the bag's."""

    def wheels(self, *args) -> None:
        """The wheels' joint states: the recording has them under /motors, this is the bag's."""

    def arrival(self, step: int, time: float, exposed: float) -> None:
        """A decoded pose reaching the estimator at `time`: its age (s) since its exposure, the camera's latency."""
        self._row(self.entities.age, step, time, time - exposed)

    def plan_version(self, step: int, time: float, path: np.ndarray) -> None:
        """A replan's path, in force from `time` on."""
        self._at(step, time)
        self.rec.log(self.paths.plan, plan_strip(path))

    def event(self, kind: Event, step: int, time: float, text: str, warn: bool = False) -> None:
        """A line of the run's story: a replan, a safety stop, the robot moving again."""
        self._at(step, time)
        self.rec.log(
            self.paths.event(kind), rr.TextLog(text, level=rr.TextLogLevel.WARN if warn else rr.TextLogLevel.INFO)
        )

    def separation(self, step: int, time: float, gap: float) -> None:
        """A fleet's smallest true gap between two robots' footprints (m), on its first robot's recording."""
        self._row(self.entities.separation, step, time, gap)

    def movers(
        self,
        step: int,
        time: float,
        rows: np.ndarray,
        present: np.ndarray,
        centres: np.ndarray,
        radii: np.ndarray,
        height: float,
    ) -> None:
        """Where the obstacles that move or appear are at a recorded frame: their scenario rows (k,), whether each is
        there yet (k,), centres (k, 2), radii (k,); those there are drawn."""
        centres, radii = centres[present], radii[present]
        self._at(step, time)
        self.rec.log(
            "/world/obstacles/moving",
            rr.Cylinders3D(
                lengths=np.full(len(radii), height),
                radii=radii,
                centers=np.column_stack([centres, np.full(len(radii), height / 2)]).reshape(-1, 3),
                colors=[OBSTACLE_COLOUR],
            ),
        )

    def errors_tracking(self, step: int, time: float, cross_track: float, heading_deg: float) -> None:
        """The true pose against the plan: cross-track (m, left positive) and heading error (deg)."""
        self._row(self.entities.tracking, step, time, cross_track, heading_deg)

    def flush(self) -> None:
        """Send every buffered series as columns, and the trails as they stand."""
        if self.motor_rows:
            rows = np.concatenate(self.motor_rows)
            steps, times = rows[:, 0].astype(np.int64), rows[:, 1]
            for k, quantity in enumerate(("voltage", "current", "speed", "speed_setpoint")):
                for side_index, side in enumerate(("left", "right")):
                    values = rows[:, 2 + 2 * k + side_index]
                    self._columns(
                        f"{self.paths.motors}/{side}/{quantity}", steps, times, rr.Scalars.columns(scalars=values)
                    )
            self.motor_rows, self.motor_count = [], 0
        for entities, rows in self.series.items():
            table = np.array(rows)
            steps, times = table[:, 0].astype(np.int64), table[:, 1]
            for k, entity in enumerate(entities):
                self._columns(entity, steps, times, rr.Scalars.columns(scalars=table[:, 2 + k]))
        for entity, rows in self.poses.items():
            table = np.array(rows)
            steps, times = table[:, 0].astype(np.int64), table[:, 1]
            half = 0.5 * table[:, 4]
            quaternions = np.column_stack([np.zeros((len(half), 2)), np.sin(half), np.cos(half)])
            translations = np.column_stack([table[:, 2:4], np.zeros(len(half))])
            self._columns(
                entity, steps, times, rr.Transform3D.columns(translation=translations, quaternion=quaternions)
            )
        steps, times, pinholes = self.window_pinholes
        if steps:
            columns = rr.Pinhole.columns(
                image_from_camera=[K for K, _ in pinholes],
                resolution=[size for _, size in pinholes],
                camera_xyz=[rr.ViewCoordinates.RDF] * len(steps),
                image_plane_distance=[0.3] * len(steps),
            )
            self._columns(self.paths.window, steps, times, columns)
            self.window_pinholes = ([], [], [])
        steps, times, strips = self.tags
        if steps:
            self._columns(
                self.paths.tag,
                steps,
                times,
                # One (frames, 5, 2) array: the SDK converts it at once, a list strip by strip (30 us each).
                rr.LineStrips2D.columns(strips=np.stack(strips), labels=[self.tag_label] * len(strips)),
            )
        self._log_trails()
        self.series.clear()
        self.poses.clear()
        self.tags = ([], [], [])

    def _log_trails(self) -> None:
        """Each trail as it stands, stamped at the newest true pose (nothing when none has come since the last)."""
        if self.trail_stamp is None or self.trail_stamp == self.trails_at:
            return
        self.trails_at = self.trail_stamp
        self._at(*self.trail_stamp)
        for name, (xs, ys) in self.trails.items():
            points = np.column_stack([xs, ys, np.full(len(xs), TRAIL_HEIGHT)])
            strip = rr.LineStrips3D([points], colors=[ROBOT_COLOURS[name]], radii=[0.003])
            self.rec.log(f"{self.paths.trail}/{name}", strip)

    def _columns(self, entity: str, steps, times, columns) -> None:
        indexes = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=nanoseconds(times))]
        rr.send_columns(entity, indexes=indexes, columns=columns, recording=self.rec)

    def _at(self, step: int, time: float) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("sim_time", duration=nanoseconds(time))

    def _send_images(self) -> None:
        """Send the encoded frames as one column batch per entity."""
        batch, self.encoded = self.encoded, []
        for entity in sorted({row[0] for row in batch}):
            rows = [row for row in batch if row[0] == entity]
            steps = np.array([step for _, step, _, _ in rows])
            times = np.array([time for _, _, time, _ in rows])
            blobs = [jpeg if isinstance(jpeg, bytes) else jpeg.result() for *_, jpeg in rows]
            columns = rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(rows))
            self._columns(entity, steps, times, columns)

    def send(self) -> None:
        """Send what is buffered, the frames still encoding included."""
        self._send_images()
        self.flush()

    def close(self) -> None:
        """Send what is buffered and stop the encoder's thread; closing twice is harmless."""
        self.send()
        if self.encoder is not None:
            self.encoder.shutdown(wait=True)
            self.encoder = None
