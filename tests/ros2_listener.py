"""A real rclpy node in a process of its own, for tests/test_ros2.py: it subscribes to a run's topics, counts what
arrives and keeps each message's stamp, and on SIGINT or SIGTERM writes them as JSON to the file it was given.
With robot names, a fleet's: each robot's topics under its name (/east/odom), the world's once.

    python tests/ros2_listener.py OUT.json [NAME ...]   (prints "ready" once subscribed)
"""

import json
import signal
import sys

import rclpy
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

WORLD = {"/clock": Clock, "/tf": TFMessage, "/tf_static": TFMessage}
ROBOT = {
    "/odom": Odometry,
    "/ground_truth/odom": Odometry,
    "/cmd_vel": TwistStamped,
    "/joint_states": JointState,
    "/plan": Path,
}
LATCHED = ("/tf_static", "/plan")


def stamp_of(message) -> int:
    """The message's time stamp in nanoseconds (a Clock's own, a TFMessage's first transform's, else its header's)."""
    if isinstance(message, Clock):
        stamp = message.clock
    elif isinstance(message, TFMessage):
        stamp = message.transforms[0].header.stamp
    else:
        stamp = message.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def main() -> None:
    out, names = sys.argv[1], sys.argv[2:] or [None]
    topics = {**WORLD}
    for name in names:
        topics.update({topic if name is None else f"/{name}{topic}": kind for topic, kind in ROBOT.items()})
    rclpy.init()
    node = Node("listener")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    stamps: dict[str, list[int]] = {topic: [] for topic in topics}
    for topic, kind in topics.items():
        node.create_subscription(
            kind,
            topic,
            lambda message, topic=topic: stamps[topic].append(stamp_of(message)),
            latched if topic.endswith(LATCHED) else qos,
        )
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    print("ready", flush=True)
    while not stopping:
        rclpy.spin_once(node, timeout_sec=0.05)
    for _ in range(40):  # what is still on its way
        rclpy.spin_once(node, timeout_sec=0.05)
    with open(out, "w") as file:
        json.dump(stamps, file)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
