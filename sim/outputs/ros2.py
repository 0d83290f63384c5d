"""A run live in ROS 2: a node that publishes, as the run goes and stamped in sim time, the topics the bag carries
(sim/outputs/rosbag.py), with the same names, frames and meanings (the `ros2` extra: the Kilted wheels).

The messages are the bag's own: packed to CDR on the loop's thread, as the bag packs them, and handed to a thread
of their own that publishes them in order (a publish() costs milliseconds of wall time, which the loop must not
wait for), none dropped. Each topic's message type is loaded from its package's Python module. tf2_msgs (/tf,
/tf_static) has no wheel of its own: a sourced ROS 2 installation has it, and `make install` builds it into the
environment from its interface definition (scripts/build_tf2_msgs.py); a package still missing leaves its topics
unpublished, said on stderr once, and the run's summary says which were (`ros2.published`). A fleet's node publishes
each robot's topics under its name, as its bag does, and takes a new goal for each on /<name>/goal_pose.

QoS as ROS 2 users expect it: camera images and their camera_info as sensor data (best effort), /tf_static, /plan
and /obstacles latched (transient local: a subscriber that comes later gets the last), every other topic reliable. Discovery follows ROS 2's own settings: the tests and benchmarks run
inside a network namespace of their own with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

import importlib
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass

from planner.bounds import bounded, check_bounds
from sim.errors import BadInput, ControllerSilent
from sim.outputs.rosbag import BagLog, BagWorld, robot_topic

INSTALL = "pip install -e '.[ros2]'"
# tf2_msgs has no wheel: a sourced ROS 2 installation has it, or the install builds it (scripts/build_tf2_msgs.py).
UNPUBLISHED = "their message package is missing (python scripts/build_tf2_msgs.py builds tf2_msgs)"
# The node's name; topics are absolute unless the scenario gives a namespace.
NODE = "diffbot"
# The topics published as sensor data (best effort, the last few kept), and those latched (their last message kept
# for a subscriber that comes later, as a map's is: the static frames, the plan in force, the obstacles).
SENSOR_TOPICS = ("/camera/image_raw", "/camera/camera_info")
LATCHED_TOPICS = ("/tf_static", "/plan", "/obstacles")
# How long a closing node waits for its subscribers to acknowledge what it sent (s of wall time, all topics).
ACK_WAIT_S = 2.0
# How many messages a reliable topic keeps for a subscriber that is slow to take them.
RELIABLE_DEPTH = 1000


@dataclass(frozen=True, kw_only=True)
class Ros2Config:
    """[ros2]: the ROS 2 domain the run's node joins, the namespace its topics go under ("" for none), and how many
    subscribers of /clock the run waits for before its first message (0: none; at most wait_s of wall time, then it
    is bad input), so that a node started beside it hears it from t = 0 (discovery takes a moment)."""

    domain_id: int = bounded(0, 0, 232, "ROS 2 domain ids on Linux")
    namespace: str = ""
    wait_subscribers: int = bounded(0, 0, 100, "subscribers of /clock awaited before the run starts")
    images: bool = True  # /camera/image_raw and /camera/camera_info (false: neither, and no frame rendered for them)
    wait_s: float = bounded(10.0, 0.1, 600.0, "s of wall time the run waits for them")

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.namespace and not all(part.isidentifier() for part in self.namespace.strip("/").split("/")):
            raise ValueError(f"ros2.namespace {self.namespace!r}: names of letters, digits and _ between /")


class Ros2Unavailable(BadInput):
    """The ros2 extra is missing, or ROS 2 cannot start here."""


def require() -> None:
    """BadInput unless rclpy imports."""
    try:
        import rclpy  # noqa: F401  (the optional extra)
    except ImportError as error:
        raise Ros2Unavailable(f"--ros2: the ros2 extra is not installed ({error}): {INSTALL}") from None


class LiveLog(BagLog):
    """The bag's messages, published live by a node of the run's instead of written to a file."""

    def __init__(self, config: Ros2Config, controlled: bool = False) -> None:
        """controlled: a ROS 2 controller drives the wheels (Ros2Controller): /cmd_vel is its, not the run's."""
        require()
        super().__init__()
        self.config = config
        self.controlled = controlled
        self.frames_logged = config.images
        self.executor = self.spinner = None
        self.published: dict[str, int] = {}
        self.pending: queue.SimpleQueue = queue.SimpleQueue()
        self.context = self.node = self.thread = None
        self.publishers: dict = {}
        self.failure: BaseException | None = None
        self.controller: Ros2Controller | None = None
        # Where each robot's /goal_pose goes, by its name (None: a robot alone): Simulation.set_goal(x, y, theta).
        self.goal_sinks: dict = {}
        self.malformed_goals = 0

    def open(self, world: BagWorld) -> None:
        """Start the node, its publishers and its publishing thread; then what never changes, as the bag does."""
        import rclpy
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

        self.context = rclpy.Context()
        try:
            rclpy.init(context=self.context, domain_id=self.config.domain_id)
            self.node = Node(NODE, namespace=self.config.namespace or None, context=self.context)
        except Exception as error:  # no RMW, a domain it cannot join
            self.shutdown()
            raise Ros2Unavailable(f"--ros2: ROS 2 cannot start here ({error})") from None
        reliable = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=RELIABLE_DEPTH, reliability=ReliabilityPolicy.RELIABLE
        )
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        kinds = {topic: _message_type(msgtype) for topic, msgtype in self.topics().items()}
        for topic, kind in kinds.items():
            base = self.kind(topic)
            unwanted = (self.controlled and base == "/cmd_vel") or (base in SENSOR_TOPICS and not self.config.images)
            if kind is None or unwanted:
                continue
            qos = qos_profile_sensor_data if base in SENSOR_TOPICS else latched if base in LATCHED_TOPICS else reliable
            name = topic.lstrip("/") if self.config.namespace else topic
            self.publishers[topic] = self.node.create_publisher(kind, name, qos)
            self.published[topic] = 0
        missing = sorted(topic for topic, kind in kinds.items() if kind is None)
        if missing:
            print(f"--ros2: {', '.join(missing)} not published: {UNPUBLISHED}", file=sys.stderr)
        self._await_subscribers()
        self.thread = threading.Thread(target=self._publish, name="ros2", daemon=True)
        self.thread.start()
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor

        # A new goal, as RViz sends one (reliable; transient local takes one published before the run came too), for
        # each robot under its name.
        for robot, sink in self.goal_sinks.items():
            goal = robot_topic(robot, "/goal_pose")
            goal = goal.lstrip("/") if self.config.namespace else goal
            self.node.create_subscription(PoseStamped, goal, lambda m, sink=sink: self._goal(m, sink), latched)
        # The node's subscriptions are served on a thread of their own.
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spinner = threading.Thread(target=self._spin, name="ros2-spin", daemon=True)
        self.spinner.start()
        self.writer = self  # the bag's writes come here (write() below), each under its topic's name
        self.connections = {topic: topic for topic in self.topics()}
        self.shown = "ROS 2"
        self._opened(world)

    def _await_subscribers(self) -> None:
        """Wait until /clock has as many subscribers as [ros2] wait_subscribers asks (Ros2Unavailable after wait_s)."""
        wanted, clock = self.config.wait_subscribers, self.publishers.get("/clock")
        deadline = time.monotonic() + self.config.wait_s
        while wanted and clock.get_subscription_count() < wanted:
            if time.monotonic() > deadline:
                found = clock.get_subscription_count()
                self.shutdown()
                raise Ros2Unavailable(
                    f"ros2.wait_subscribers: {found} of {wanted} subscribers of /clock came in {self.config.wait_s:g} s"
                )
            time.sleep(0.01)

    def _goal(self, message, sink) -> None:
        """/goal_pose: handed to its robot's run (a sink of goal_sinks: Simulation.set_goal) as (x, y, yaw)."""
        p, q = message.pose.position, message.pose.orientation
        values = (p.x, p.y, 2.0 * math.atan2(q.z, q.w))
        if not all(math.isfinite(v) for v in values):
            self.malformed_goals += 1
        else:
            sink(*values)

    def flush(self) -> None:
        """Return once every message queued so far has been published."""
        done = threading.Event()
        self.pending.put(done)
        done.wait()

    def _spin(self) -> None:
        while self.context is not None and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # the context shut down under the executor: the run is closing
                return

    def close(self) -> None:
        """Publish what is still queued, then stop the thread and the node; closing twice is harmless."""
        if self.thread is not None:
            self.pending.put(None)
            self.thread.join()
            self.thread = None
            self._await_acks()
        self.writer = None
        self.shutdown()
        if self.failure is not None:
            failure, self.failure = self.failure, None
            raise Ros2Unavailable(f"--ros2: publishing failed ({failure})")

    def _await_acks(self) -> None:
        """Until every subscriber has acknowledged what the reliable topics sent (ACK_WAIT_S at most in all): a node
        destroyed at once drops its last messages on the way, the run's last /tf among them."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + ACK_WAIT_S
        for publisher in self.publishers.values():
            left = deadline - time.monotonic()
            if left <= 0 or not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                return

    def abort(self) -> None:
        self.close()

    def shutdown(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
            self.executor = None
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        if self.context is not None:
            if self.context.ok():
                self.context.shutdown()
            self.context = None

    def report(self) -> dict:
        """summary.json's `ros2`: what was published per topic, and what a controller on /cmd_vel sent."""
        taken = self.controller.stats if self.controller is not None else None
        return {
            "published": dict(self.published),
            "commands": 0 if taken is None else taken.commands,
            "stale": 0 if taken is None else taken.stale,
            "malformed": self.malformed_goals + (0 if taken is None else taken.malformed),
        }

    # The bag's writer, in the bag's calls.

    def write(self, topic: str, _nanoseconds: int, data: bytes) -> None:
        """A message of the bag's, as CDR, to be published on its topic (one not published is dropped)."""
        if topic in self.publishers:
            self.pending.put((topic, bytes(data)))  # rosbags serializes to a memoryview; rclpy takes bytes

    def _publish(self) -> None:
        """The publishing thread: each queued message in order, until close()."""
        while (item := self.pending.get()) is not None:
            if isinstance(item, threading.Event):  # a flush: everything before it is out
                item.set()
                continue
            topic, data = item
            try:
                self.publishers[topic].publish(data)
                self.published[topic] += 1
            except Exception as error:  # the node went away under us: say so at close
                self.failure = self.failure or error


def _message_type(msgtype: str):
    """The Python class of a ROS 2 message type ("nav_msgs/msg/Odometry"), or None if its package is missing."""
    package, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        return None


@dataclass
class CommandStats:
    """What came on /cmd_vel: commands taken, periods whose newest command was stale (real time: the wheels stopped),
    and messages that were not a finite Twist."""

    commands: int = 0
    stale: int = 0
    malformed: int = 0


class Ros2Controller:
    """The Controller protocol answered by a ROS 2 node on /cmd_vel (geometry_msgs/Twist or TwistStamped: m/s and
    rad/s in base_link), over the run's live node (LiveLog, controlled).

    Lockstep (the default): at each control step the run's /clock and the estimate (/odom) go out first, then the
    run waits for the command of that step: a TwistStamped stamped with it, or the first Twist after it; silence for
    `timeout_s` ends the run (ControllerSilent, exit 1). Real time: the newest command is applied as it stands, and
    the wheels stop once it is older than `stale_s` of wall time. The run judges the goal itself; the node is done
    once it commands nothing with the estimate within the goal's tolerance."""

    wheel_commands = False  # (v, omega), as the scenario's controllers answer

    def __init__(
        self, live: LiveLog, realtime: bool, timeout_s: float, tolerance: tuple[float, float], stale_s: float = 0.25
    ) -> None:
        self.live, self.realtime, self.timeout_s, self.stale_s = live, realtime, timeout_s, stale_s
        self.tolerance_m, self.tolerance_rad = tolerance[0], math.radians(tolerance[1])
        self.stats = CommandStats()
        self.lock = threading.Condition()
        self.newest: tuple[int, float, float, float] | None = None  # (arrival number, stamp s or nan, v, omega)
        self.arrivals = 0
        self.goal = None
        self.done = False
        live.controller = self

    def attach(self) -> None:
        """Subscribe to /cmd_vel, once the live node is open and a controller has come."""
        from geometry_msgs.msg import Twist, TwistStamped
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
        name = "cmd_vel" if self.live.config.namespace else "/cmd_vel"
        node = self.live.node
        # One type a topic in a DDS participant: the one the controller publishes (Twist unless it stamps them).
        if self._await_controller() == "geometry_msgs/msg/TwistStamped":
            stamped = lambda m: self._heard(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.twist)  # noqa: E731
            self.subscription = node.create_subscription(TwistStamped, name, stamped, qos)
        else:
            self.subscription = node.create_subscription(Twist, name, lambda m: self._heard(math.nan, m), qos)

    def _await_controller(self) -> str:
        """Wait (at most timeout_s) until a node publishes on /cmd_vel and hears /odom (in lockstep, what the run
        publishes before it would be lost to it); the type it publishes."""
        node, odom = self.live.node, self.live.publishers["/odom"]
        name = node.resolve_topic_name("cmd_vel" if self.live.config.namespace else "/cmd_vel")
        deadline = time.monotonic() + self.timeout_s
        while not (publishers := node.get_publishers_info_by_topic(name)) or odom.get_subscription_count() < 1:
            if time.monotonic() > deadline:
                raise ControllerSilent(
                    f"--ros2-control: no node publishing /cmd_vel and hearing /odom came in {self.timeout_s:g} s"
                )
            time.sleep(0.01)
        return publishers[0].topic_type

    def _heard(self, stamp: float, twist) -> None:
        v, omega = twist.linear.x, twist.angular.z
        with self.lock:
            if not (math.isfinite(v) and math.isfinite(omega)):
                self.stats.malformed += 1
                return
            self.arrivals += 1
            self.newest = (self.arrivals, stamp, float(v), float(omega), time.monotonic())
            self.lock.notify_all()

    def reset(self, path, goal) -> None:
        self.goal, self.done = goal, False

    def follow(self, path) -> None:
        """A replan's path: the node hears it on /plan."""

    def step(self, estimate, t: float) -> tuple[float, float]:
        seen = self.arrivals
        self.live.flush()  # /clock and /odom of this step are out
        with self.lock:
            if self.realtime:
                newest = self.newest
                if newest is None or time.monotonic() - newest[4] > self.stale_s:
                    self.stats.stale += newest is not None
                    command = (0.0, 0.0)
                else:
                    command = newest[2], newest[3]
            else:
                deadline = time.monotonic() + self.timeout_s
                while not self._answers(seen, t):
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise ControllerSilent(
                            f"--ros2-control: no command on /cmd_vel for {self.timeout_s:g} s (at {t:.2f} s sim)"
                        )
                    self.lock.wait(left)
                command = self.newest[2], self.newest[3]
            self.stats.commands += 1
        self._judge(estimate, command)
        return command

    def _answers(self, seen: int, t: float) -> bool:
        """Whether the newest command answers the step at sim time t: stamped with it, or unstamped and newer."""
        newest = self.newest
        if newest is None or newest[0] <= seen:
            return False
        return math.isnan(newest[1]) or abs(newest[1] - t) < 5e-4

    def _judge(self, estimate, command) -> None:
        """Done: nothing commanded, and the estimate on the goal within its tolerance."""
        if self.goal is None or command != (0.0, 0.0):
            self.done = False
            return
        position = math.hypot(estimate[0] - self.goal[0], estimate[1] - self.goal[1])
        heading = abs(math.remainder(estimate[2] - self.goal[2], 2 * math.pi))
        self.done = position <= self.tolerance_m and heading <= self.tolerance_rad

    def link_report(self) -> dict:
        return {"commands": self.stats.commands, "stale": self.stats.stale, "malformed": self.stats.malformed}
