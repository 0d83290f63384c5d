"""A run as a ROS 2 bag: rosbag2 in MCAP storage, written as the run goes with `rosbags` (pure Python, no ROS).

Topics and types (contract), every message stamped in sim time and logged at its stamp:
  /clock               rosgraph_msgs/Clock              each control step
  /tf                  tf2_msgs/TFMessage               each control step: odom -> base_link (the estimate the
                                                        controller used), base_link -> each wheel's link
  /tf_static           tf2_msgs/TFMessage               once, latched: map -> odom, map -> camera
  /odom                nav_msgs/Odometry                each control step once a tag was decoded: the estimate,
                                                        with the filter's covariance, and the odometry's twist
  /ground_truth/odom   nav_msgs/Odometry                each control step: MuJoCo's pose and velocity
  /cmd_vel             geometry_msgs/TwistStamped       each control step: what the wheels were asked for
  /joint_states        sensor_msgs/JointState           each control step: wheel angle, speed and torque
  /plan                nav_msgs/Path                    the plan at t = 0, each replan's at its time
  /obstacles           visualization_msgs/MarkerArray   at t = 0; the moving ones again at each recorded frame
  /camera/image_raw    sensor_msgs/Image                full frames at the recording's rate, as the decoder saw them
  /camera/camera_info  sensor_msgs/CameraInfo           with each image: the calibration the decoder used

The frame tree is REP 105's: `map` is the arena's frame (the camera measures in it, so `odom` coincides with it),
`base_link` the axle centre on the floor (x forward, z up), `camera` the camera's optical frame (x right, y down,
z along the view), placed where the decoder believes the camera is.

A fleet's bag, as ROS 2 multi-robot setups name them: each robot's topics under its name (/<name>/odom,
/<name>/ground_truth/odom, /<name>/cmd_vel, /<name>/joint_states, /<name>/plan) and its frames too (<name>/odom,
<name>/base_link, <name>/wheel_left_link), in one tree on the one /tf: map -> <name>/odom (static) -> <name>/base_link.
/clock, /tf, /tf_static, /obstacles and the camera's topics are the world's, once.
"""

import functools
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.errors import BadInput
from sim.outputs import cdr
from sim.outputs.folder import OutputError
from sim.outputs.log import NullLog

INSTALL = "pip install -e '.[rosbag]'"
FRAMES = {"map": "map", "odom": "odom", "base": "base_link", "camera": "camera"}
WHEEL_LINKS = ("wheel_left_link", "wheel_right_link")
WHEEL_JOINTS = ("wheel_left", "wheel_right")
# Every topic and its type, by the name a robot alone's has (a fleet's robot's own go under its name: ROBOT_TOPICS).
TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/odom": "nav_msgs/msg/Odometry",
    "/ground_truth/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/TwistStamped",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/plan": "nav_msgs/msg/Path",
    "/obstacles": "visualization_msgs/msg/MarkerArray",
    "/camera/image_raw": "sensor_msgs/msg/Image",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
}
ROBOT_TOPICS = ("/odom", "/ground_truth/odom", "/cmd_vel", "/joint_states", "/plan")
# The variance given to what the floor holds fixed (z, roll, pitch) beside a filter's planar covariance.
PLANAR_VARIANCE = 1e-9
PLANAR_AXES = (0, 1, 5)  # x, y and yaw among ROS's (x, y, z, roll, pitch, yaw)
OBSTACLE_RGBA = (0.15, 0.35, 0.8, 1.0)
MARKER_ADD, MARKER_DELETE, MARKER_CYLINDER = 0, 2, 3
ZEROS_36 = [0.0] * 36  # a covariance left unknown


def robot_topic(robot: str | None, topic: str) -> str:
    """A robot's topic by its name: a robot alone's as TOPICS names it, a fleet's robot's under its name."""
    return topic if robot is None else f"/{robot}{topic}"


def robot_frame(robot: str | None, frame: str) -> str:
    """A robot's frame (odom, base_link, a wheel's link) by its name, as tf2 multi-robot trees prefix them."""
    return frame if robot is None else f"{robot}/{frame}"


def require() -> None:
    """BagUnavailable (bad input) unless the optional rosbags extra is installed."""
    try:
        import rosbags.rosbag2  # noqa: F401
    except ImportError:
        raise BagUnavailable(f"--rosbag needs the optional rosbags extra, not installed here: {INSTALL}") from None


@dataclass(frozen=True)
class BagWorld:
    """What the bag says once: the decoder's camera (K (3, 3), distortion, size, world-to-camera rotation and its
    centre), the wheels' geometry, the fixed obstacles (n, 3: x, y, radius) and their scenario rows, and the
    obstacles' height."""

    K: np.ndarray
    distortion: np.ndarray
    width: int
    height: int
    rotation: np.ndarray
    position: np.ndarray
    wheel_radius: float
    half_track: float
    obstacles: np.ndarray
    obstacle_rows: np.ndarray
    obstacle_height: float


def _timed(method):
    """A bag method whose wall time is added to the bag's `seconds` (a robot's view adds to its bag's)."""

    @functools.wraps(method)
    def timed(self, *args, **kwargs):
        started = time.perf_counter()
        try:
            return method(self, *args, **kwargs)
        finally:
            getattr(self, "bag", self).seconds += time.perf_counter() - started

    return timed


class BagLog:
    """The run's ROS 2 bag: the writer, and what is the world's (/clock, /tf_static, /obstacles, the camera). Each
    robot's messages come through its view, `robot(name)`, the Log its lane is given.

    Made before the run's folder is taken (so a missing extra is bad input before anything is written), opened in
    the folder, closed whatever ends the run. A write that fails is an OutputError naming the bag."""

    frames_logged = True  # the frames recorded whole, as /camera/image_raw

    def __init__(self) -> None:
        require()
        from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

        self.store = _typestore()
        self.types = self.store.types
        forever = QosTime(2147483647, 4294967295)
        self.latched = Qos(
            QosHistory.KEEP_LAST,
            1,
            QosReliability.RELIABLE,
            QosDurability.TRANSIENT_LOCAL,
            forever,
            forever,
            QosLiveliness.AUTOMATIC,
            forever,
            avoid_ros_namespace_conventions=False,
        )
        self.writer = None
        self.path: Path | None = None
        self.world: BagWorld | None = None
        self.connections: dict = {}
        self.camera_info = None
        self.robots: list[RobotBag] = []
        # Wall time in open, close, the estimate, frames, plans and markers (the control step's truth, command and
        # wheels are timed by the loop, which gathers them).
        self.seconds = 0.0
        self.clock_packer = cdr.clock()
        self.last_clock = -math.inf
        self.image_heads: dict[tuple, cdr.Packer] = {}

    def robot(self, name: str | None = None) -> "RobotBag":
        """The Log of one robot's messages (name None: a robot alone, under TOPICS' names), made before open."""
        view = RobotBag(self, name)
        self.robots.append(view)
        return view

    def topics(self) -> dict[str, str]:
        """Every topic of this bag and its type: the world's, and each robot's under its name."""
        names = [view.name for view in self.robots] or [None]
        world = {topic: kind for topic, kind in TOPICS.items() if topic not in ROBOT_TOPICS}
        robots = {robot_topic(name, topic): TOPICS[topic] for name in names for topic in ROBOT_TOPICS}
        return {**world, **robots}

    @staticmethod
    def kind(topic: str) -> str:
        """The name a robot alone gives the topic ("/r1/odom" -> "/odom"): what its QoS and meaning go by."""
        if topic in TOPICS:
            return topic
        return "/" + topic.lstrip("/").split("/", 1)[1]

    @_timed
    def open(self, path: Path, world: BagWorld, shown: Path | None = None) -> None:
        """Start the bag in `path` (a new folder the writer makes), with what never changes; `shown`: the path its
        errors name (where it is published once whole; default `path`)."""
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path, self.world, self.shown = path, world, path if shown is None else shown
        try:
            self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
            self.writer.open()
            for topic, msgtype in self.topics().items():
                qos = [self.latched] if topic == "/tf_static" else []
                self.connections[topic] = self.writer.add_connection(
                    topic, msgtype, typestore=self.store, offered_qos_profiles=qos
                )
        except Exception as error:
            raise self._failed(error) from None
        self._opened(world)

    def _opened(self, world: BagWorld) -> None:
        """What never changes, written once the writer is open: the camera's calibration, /tf_static (map -> each
        robot's odom, map -> camera), /obstacles."""
        self.world = world
        self.camera_info = self._camera_info(world)
        for view in self.robots:
            view.opened(world)
        T = self.types
        names = [view.name for view in self.robots] or [None]
        static = [
            self._transform(
                0.0, FRAMES["map"], robot_frame(name, FRAMES["odom"]), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
            )
            for name in names
        ]
        static.append(
            self._transform(0.0, FRAMES["map"], FRAMES["camera"], tuple(world.position), _quaternion(world.rotation.T))
        )
        self._write("/tf_static", 0.0, T["tf2_msgs/msg/TFMessage"](transforms=static))
        self._write("/obstacles", 0.0, self._markers(0.0, world.obstacle_rows, world.obstacles, MARKER_ADD))

    def clock(self, time: float) -> None:
        """A control step begins: /clock, once a step however many robots' lanes say so."""
        if time > self.last_clock:
            self.last_clock = time
            self._raw("/clock", time, self.clock_packer.pack(_stamp(time)))

    @_timed
    def frame(
        self, step: int, time: float, image: np.ndarray | None, corners, decoded: np.ndarray | None, jpeg=None
    ) -> None:
        """A full frame as the decoder saw it (grey, after the camera's whole chain), with the camera's calibration."""
        if decoded is None:
            return
        height, width = decoded.shape[:2]
        channels = 1 if decoded.ndim == 2 else decoded.shape[2]
        key = height, width, channels
        if key not in self.image_heads:
            encoding = "mono8" if channels == 1 else "rgb8"
            self.image_heads[key] = cdr.image_head(FRAMES["camera"], height, width, encoding, channels)
        pixels = np.ascontiguousarray(decoded, dtype=np.uint8)
        self._raw("/camera/image_raw", time, self.image_heads[key].pack(_stamp(time)) + pixels.tobytes())
        self.camera_info.header = self._header(time, FRAMES["camera"])
        self._write("/camera/camera_info", time, self.camera_info)

    @_timed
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
        """The moving obstacles at a recorded frame: scenario rows (k,), whether each is there, centres (k, 2), radii."""
        rows, present = np.asarray(rows, dtype=int), np.asarray(present, dtype=bool)
        obstacles = np.column_stack([np.asarray(centres, dtype=float).reshape(-1, 2), np.asarray(radii, dtype=float)])
        added = self._markers(time, rows[present], obstacles[present], MARKER_ADD)
        removed = self._markers(time, rows[~present], obstacles[~present], MARKER_DELETE)
        added.markers.extend(removed.markers)
        self._write("/obstacles", time, added)

    @_timed
    def close(self) -> None:
        """Write the bag's index and metadata; closing twice, or a bag never opened, is harmless."""
        writer, self.writer = self.writer, None
        if writer is None:
            return
        try:
            writer.close()
        except Exception as error:
            writer.abort()
            raise self._failed(error) from None

    def abort(self) -> None:
        """Let the bag go unfinished (its folder is removed by the caller)."""
        writer, self.writer = self.writer, None
        if writer is not None:
            try:
                writer.abort()
            except Exception:  # the bag is being thrown away: how its file closes does not matter
                pass

    # Messages.

    def _write(self, topic: str, time: float, message) -> None:
        if self.writer is None:
            return
        try:
            data = self.store.serialize_cdr(message, TOPICS[self.kind(topic)])
            self.writer.write(self.connections[topic], _nanoseconds(time), data)
        except Exception as error:
            raise self._failed(error) from None

    def _raw(self, topic: str, time: float, data: bytes) -> None:
        if self.writer is None:
            return
        try:
            self.writer.write(self.connections[topic], _nanoseconds(time), data)
        except Exception as error:
            raise self._failed(error) from None

    def _failed(self, error: Exception) -> OutputError:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else str(error) or type(error).__name__
        return OutputError(f"{self.shown}: cannot write the ROS 2 bag ({reason})")

    def _stamp(self, time: float):
        sec, nanosec = _stamp(time)
        return self.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)

    def _header(self, time: float, frame: str):
        return self.types["std_msgs/msg/Header"](stamp=self._stamp(time), frame_id=frame)

    def _vector(self, x: float, y: float, z: float):
        return self.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def _pose(self, x: float, y: float, theta: float, z: float = 0.0):
        T = self.types
        qx, qy, qz, qw = _yaw(theta)
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )

    def _transform(self, time: float, parent: str, child: str, translation: tuple, rotation: tuple):
        T = self.types
        qx, qy, qz, qw = rotation
        return T["geometry_msgs/msg/TransformStamped"](
            header=self._header(time, parent),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=self._vector(*(float(v) for v in translation)),
                rotation=T["geometry_msgs/msg/Quaternion"](x=float(qx), y=float(qy), z=float(qz), w=float(qw)),
            ),
        )

    def _markers(self, time: float, rows: np.ndarray, obstacles: np.ndarray, action: int):
        """Obstacles (k, 3: x, y, radius) as cylinders, each marker's id its scenario row."""
        T = self.types
        height = self.world.obstacle_height
        colour = T["std_msgs/msg/ColorRGBA"](
            r=OBSTACLE_RGBA[0], g=OBSTACLE_RGBA[1], b=OBSTACLE_RGBA[2], a=OBSTACLE_RGBA[3]
        )
        lifetime = T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
        markers = [
            T["visualization_msgs/msg/Marker"](
                header=self._header(time, FRAMES["map"]),
                ns="obstacles",
                id=int(row),
                type=MARKER_CYLINDER,
                action=action,
                pose=self._pose(x, y, 0.0, z=height / 2),
                scale=self._vector(2 * r, 2 * r, height),
                color=colour,
                lifetime=lifetime,
                frame_locked=False,
                points=[],
                colors=[],
                texture_resource="",
                texture=T["sensor_msgs/msg/CompressedImage"](
                    header=self._header(time, ""), format="", data=np.zeros(0, np.uint8)
                ),
                uv_coordinates=[],
                text="",
                mesh_resource="",
                mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
                mesh_use_embedded_materials=False,
            )
            for row, (x, y, r) in zip(rows.tolist(), obstacles.tolist())
        ]
        return T["visualization_msgs/msg/MarkerArray"](markers=markers)

    def _camera_info(self, world: BagWorld):
        T = self.types
        K = np.asarray(world.K, dtype=float)
        distortion = np.asarray(world.distortion, dtype=float)
        projection = np.column_stack([K, np.zeros(3)])
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return T["sensor_msgs/msg/CameraInfo"](
            header=self._header(0.0, FRAMES["camera"]),
            height=world.height,
            width=world.width,
            distortion_model="plumb_bob" if len(distortion) == 5 else "rational_polynomial",
            d=distortion,
            k=K.reshape(-1),
            r=np.eye(3).reshape(-1),
            p=projection.reshape(-1),
            binning_x=0,
            binning_y=0,
            roi=roi,
        )


class RobotBag(NullLog):
    """One robot's messages in its bag, fed by its lane's log calls (the RunLog's names; those with no ROS topic
    are the NullLog's, dropped): /odom, /ground_truth/odom, /cmd_vel, /joint_states, /plan and its frames on /tf,
    under its name in a fleet. The world's calls (/clock, the camera's frames, the movers) go to the bag."""

    motors_logged = False  # the wheels go in at the control rate (/joint_states), not at every physics step
    control_logged = True  # the truth, the command and the wheels at each control step

    def __init__(self, bag: BagLog, name: str | None) -> None:
        self.bag, self.name, self.types = bag, name, bag.types
        self.topic = {topic: robot_topic(name, topic) for topic in ROBOT_TOPICS}
        odom, base = robot_frame(name, FRAMES["odom"]), robot_frame(name, FRAMES["base"])
        links = [robot_frame(name, link) for link in WHEEL_LINKS]
        self.base_frame = base
        # The per-step topics, packed directly (sim/outputs/cdr.py); the rest through rosbags' serializer.
        self.packers = {
            "/odom": cdr.odometry(odom, base),
            "/ground_truth/odom": cdr.odometry(FRAMES["map"], base),
            "/cmd_vel": cdr.twist_stamped(base),
            "/joint_states": cdr.joint_state(WHEEL_JOINTS),
            "wheels": cdr.transforms([(base, link) for link in links]),
            "base and wheels": cdr.transforms([(odom, base)] + [(base, link) for link in links]),
        }
        # The estimate's transform at this control step, sent on /tf with the wheels' (one message a step).
        self.base: tuple[float, list] | None = None

    @property
    def frames_logged(self) -> bool:
        return self.bag.frames_logged

    def opened(self, world: BagWorld) -> None:
        """The bag is open (a new run): nothing of a run before it carries over."""
        self.base = None

    def _raw(self, topic: str, time: float, data: bytes) -> None:
        self.bag._raw(self.topic[topic], time, data)

    @_timed
    def plan(self, time: float, path: np.ndarray) -> None:
        """The path in force from `time` on, as poses heading along it."""
        T, bag = self.types, self.bag
        header = bag._header(time, FRAMES["map"])
        headings = np.arctan2(np.diff(path[:, 1]), np.diff(path[:, 0]))
        headings = np.append(headings, headings[-1] if len(headings) else 0.0)
        poses = [
            T["geometry_msgs/msg/PoseStamped"](header=header, pose=bag._pose(x, y, theta))
            for (x, y), theta in zip(path.tolist(), headings.tolist())
        ]
        bag._write(self.topic["/plan"], time, T["nav_msgs/msg/Path"](header=header, poses=poses))

    # The loop's log calls (sim/loop/lane.py and frames.py), by the RunLog's names.

    @_timed
    def fused(self, step: int, time: float, pose, covariance, twist) -> None:
        """The estimate the controller used: /odom, and odom -> base_link on /tf (with the wheels', which follow)."""
        v, omega = twist
        values = _odometry(time, pose, _pose_covariance(covariance), (v, 0.0, omega), ZEROS_36)
        self._raw("/odom", time, self.packers["/odom"].pack(values))
        self.base = time, values[:9]  # the stamp and the pose: odom -> base_link

    def tick(self, step: int, time: float) -> None:
        """A control step begins: /clock (the bag's, once a step)."""
        self.bag.clock(time)

    def ground_truth(self, step: int, time: float, pose, velocity) -> None:
        """MuJoCo's pose and world velocity (xdot, ydot, thetadot) at a control step: /ground_truth/odom."""
        theta = pose[2]
        xdot, ydot, yaw_rate = velocity
        c, s = math.cos(theta), math.sin(theta)
        # The twist in base_link's axes, as Odometry's is.
        twist = (c * xdot + s * ydot, -s * xdot + c * ydot, yaw_rate)
        values = _odometry(time, pose, ZEROS_36, twist, ZEROS_36)
        self._raw("/ground_truth/odom", time, self.packers["/ground_truth/odom"].pack(values))

    def command(self, step: int, time: float, v: float, omega: float) -> None:
        """The forward speed (m/s) and yaw rate (rad/s) the wheel setpoints ask for."""
        sec, nanosec = _stamp(time)
        self._raw("/cmd_vel", time, self.packers["/cmd_vel"].pack((sec, nanosec, v, 0.0, 0.0, 0.0, 0.0, omega)))

    def wheels(self, step: int, time: float, angles: tuple, speeds: tuple, torques: tuple) -> None:
        """(left, right) wheel angles (rad), speeds (rad/s) and motor torques (N m): /joint_states, and each wheel's
        link on /tf (turning about its axle, base_link's y)."""
        sec, nanosec = _stamp(time)
        self._raw("/joint_states", time, self.packers["/joint_states"].pack((sec, nanosec, *angles, *speeds, *torques)))
        w, values, packer = self.bag.world, [], self.packers["wheels"]
        if self.base is not None and self.base[0] == time:
            values, packer = self.base[1], self.packers["base and wheels"]
        for side, angle in zip((1.0, -1.0), angles):
            half = 0.5 * angle
            values += [sec, nanosec, 0.0, side * w.half_track, w.wheel_radius, 0.0, math.sin(half), 0.0, math.cos(half)]
        self.bag._raw("/tf", time, packer.pack(values))

    def frame(self, *args, **kwargs) -> None:
        self.bag.frame(*args, **kwargs)

    def plan_version(self, step: int, time: float, path: np.ndarray) -> None:
        self.plan(time, path)

    def movers(self, *args) -> None:
        self.bag.movers(*args)


class BagUnavailable(BadInput):
    """--rosbag without the rosbags extra (exit 2)."""


@functools.cache
def _typestore():
    """ROS 2 Jazzy's message types (rosbags' store; building it takes 0.1 s, once a process)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _nanoseconds(time: float) -> int:
    return int(round(time * 1e9))


def _stamp(time: float) -> tuple[int, int]:
    """(sec, nanosec) of a sim time, as builtin_interfaces/Time holds it."""
    return divmod(_nanoseconds(time), 1_000_000_000)


def _pose_covariance(covariance: np.ndarray | None) -> list[float]:
    """ROS's 6 x 6 pose covariance (x, y, z, roll, pitch, yaw), row by row, from a filter's (x, y, yaw) one, what
    the floor holds fixed given PLANAR_VARIANCE; unknown (all zero) without one."""
    if covariance is None:
        return ZEROS_36
    full = np.zeros((6, 6))
    full[np.ix_(PLANAR_AXES, PLANAR_AXES)] = covariance
    full[(2, 3, 4), (2, 3, 4)] = PLANAR_VARIANCE
    return full.reshape(-1).tolist()


def _odometry(time: float, pose, pose_covariance: list, twist: tuple, twist_covariance: list) -> list:
    """nav_msgs/Odometry's numbers in cdr.odometry's order: the stamp, the planar pose (x, y, yaw) and its 6 x 6
    covariance, the twist (vx, vy, yaw rate) in base_link and its covariance."""
    sec, nanosec = _stamp(time)
    x, y, theta = pose
    _, _, qz, qw = _yaw(theta)
    vx, vy, omega = twist
    head = [sec, nanosec, x, y, 0.0, 0.0, 0.0, qz, qw]
    return head + list(pose_covariance) + [vx, vy, 0.0, 0.0, 0.0, omega] + list(twist_covariance)


def _yaw(theta: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a turn by theta about z."""
    return 0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)


def _quaternion(matrix: np.ndarray) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation matrix (3, 3)."""
    m = np.asarray(matrix, dtype=float)
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return x, y, z, w
