"""A run live in ROS 2: a node that publishes, as the run goes and stamped in sim time, the topics the bag carries
(sim/outputs/rosbag.py), with the same names, frames and meanings (the `ros2` extra: the Kilted wheels).

The messages are the bag's own: packed to CDR on the loop's thread, as the bag packs them, and handed to a thread
of their own that publishes them in order (a publish() costs milliseconds of wall time, which the loop must not
wait for), none dropped. Each topic's message type is loaded from its package's Python module; a package that is not
installed (tf2_msgs has no wheel of its own: a sourced ROS 2 installation has it) leaves its topics unpublished, and
the run's summary says which were (`ros2.published`).

QoS as ROS 2 users expect it: camera images and their camera_info as sensor data (best effort), /tf_static, /plan
and /obstacles latched (transient local: a subscriber that comes later gets the last), every other topic reliable. Discovery follows ROS 2's own settings: the tests and benchmarks run
inside a network namespace of their own with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

import importlib
import queue
import threading
import time
from dataclasses import dataclass

from planner.bounds import bounded, check_bounds
from sim.errors import BadInput
from sim.outputs.rosbag import TOPICS, BagLog, BagWorld

INSTALL = "pip install -e '.[ros2]'"
# The node's name; topics are absolute unless the scenario gives a namespace.
NODE = "diffbot"
# The topics published as sensor data (best effort, the last few kept), and those latched (their last message kept
# for a subscriber that comes later, as a map's is: the static frames, the plan in force, the obstacles).
SENSOR_TOPICS = ("/camera/image_raw", "/camera/camera_info")
LATCHED_TOPICS = ("/tf_static", "/plan", "/obstacles")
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

    def __init__(self, config: Ros2Config) -> None:
        require()
        super().__init__()
        self.config = config
        self.published: dict[str, int] = {}
        self.pending: queue.SimpleQueue = queue.SimpleQueue()
        self.context = self.node = self.thread = None
        self.publishers: dict = {}
        self.failure: BaseException | None = None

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
        for topic, msgtype in TOPICS.items():
            kind = _message_type(msgtype)
            if kind is None:
                continue
            qos = (
                qos_profile_sensor_data if topic in SENSOR_TOPICS else latched if topic in LATCHED_TOPICS else reliable
            )
            name = topic.lstrip("/") if self.config.namespace else topic
            self.publishers[topic] = self.node.create_publisher(kind, name, qos)
            self.published[topic] = 0
        self._await_subscribers()
        self.thread = threading.Thread(target=self._publish, name="ros2", daemon=True)
        self.thread.start()
        self.writer = self  # the bag's writes come here (write() below), each under its topic's name
        self.connections = {topic: topic for topic in TOPICS}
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

    def close(self) -> None:
        """Publish what is still queued, then stop the thread and the node; closing twice is harmless."""
        if self.thread is not None:
            self.pending.put(None)
            self.thread.join()
            self.thread = None
        self.writer = None
        self.shutdown()
        if self.failure is not None:
            failure, self.failure = self.failure, None
            raise Ros2Unavailable(f"--ros2: publishing failed ({failure})")

    def abort(self) -> None:
        self.close()

    def shutdown(self) -> None:
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        if self.context is not None:
            if self.context.ok():
                self.context.shutdown()
            self.context = None

    def report(self) -> dict:
        """summary.json's `ros2`: what was published per topic, and (with no controller on /cmd_vel yet) no
        commands taken."""
        return {"published": dict(self.published), "commands": 0, "stale": 0, "malformed": 0}

    # The bag's writer, in the bag's calls.

    def write(self, topic: str, _nanoseconds: int, data: bytes) -> None:
        """A message of the bag's, as CDR, to be published on its topic (one not published is dropped)."""
        if topic in self.publishers:
            self.pending.put((topic, bytes(data)))  # rosbags serializes to a memoryview; rclpy takes bytes

    def _publish(self) -> None:
        """The publishing thread: each queued message in order, until close()."""
        while (item := self.pending.get()) is not None:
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
