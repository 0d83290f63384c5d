"""A standalone ROS 2 node that drives a diffbot run, the ROS 2 twin of scripts/tuio_controller.py.

It knows only what a ROS 2 controller knows: the path in force (/plan, latched), the robot's estimated pose
(/odom, the estimate the run's controller would be given) and, for the final turn, the goal's heading (from
`diffbot plan`'s JSON with --plan, else the plan's last pose). It follows the path by pure pursuit (the same law as
tuio_controller.py's), turns to the goal's heading, and answers each /odom with a geometry_msgs/TwistStamped on
/cmd_vel stamped as that /odom was, which is what `diffbot run --ros2 --ros2-control` waits for in lockstep.

    python scripts/ros2_follower.py [--plan plan.json]
    diffbot run paper --ros2 --ros2-control --out out

Run both inside a network namespace of their own on a shared machine (docs/outputs.md, "Live in ROS 2").
"""

import argparse
import json
import math
import signal
import sys
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMessage
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuio_controller import PurePursuit  # noqa: E402  (the twin's law, beside this script)


def yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


class Follower(Node):
    """Pure pursuit from /odom along /plan, answered on /cmd_vel."""

    def __init__(self, goal_heading: float | None) -> None:
        super().__init__("follower")
        self.goal_heading, self.pursuit = goal_heading, None
        reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.commands = self.create_publisher(TwistStamped, "/cmd_vel", reliable)
        self.create_subscription(PathMessage, "/plan", self.on_plan, latched)
        self.create_subscription(PoseStamped, "/goal_pose", self.on_goal, latched)
        self.create_subscription(Odometry, "/odom", self.on_odom, reliable)

    def on_plan(self, message: PathMessage) -> None:
        """A plan (the first, or a replan's): followed from where the robot is."""
        points = np.array([[p.pose.position.x, p.pose.position.y] for p in message.poses], dtype=float)
        heading = self.goal_heading if self.goal_heading is not None else yaw(message.poses[-1].pose.orientation)
        self.pursuit = PurePursuit(points, heading) if len(points) > 1 else None

    def on_goal(self, message: PoseStamped) -> None:
        """A new goal for the run: its heading is the final turn's (the run's replan comes on /plan)."""
        self.goal_heading = yaw(message.pose.orientation)

    def on_odom(self, message: Odometry) -> None:
        pose = message.pose.pose
        v = omega = 0.0
        if self.pursuit is not None:
            v, omega, _ = self.pursuit.command(np.array([pose.position.x, pose.position.y, yaw(pose.orientation)]))
        command = TwistStamped()
        command.header.stamp = message.header.stamp  # the step this answers
        command.header.frame_id = "base_link"
        command.twist.linear.x, command.twist.angular.z = float(v), float(omega)
        self.commands.publish(command)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan", help="diffbot plan's JSON, for the goal's heading (default: the plan's last pose)")
    args = parser.parse_args(argv)
    heading = None
    if args.plan:
        heading = math.radians(json.loads(Path(args.plan).read_text())["goal"]["theta_deg"])
    rclpy.init()
    node = Follower(heading)
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    print("ready", flush=True)
    while not stopping:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
