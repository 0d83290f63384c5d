"""The run live in ROS 2 (--ros2): a real rclpy node in another process hears every message the summary says was
published, stamped as the bag stamps them; with nothing subscribed the run's numbers are the run's without it; and
what cannot be done is bad input. Every ROS 2 process runs inside a network namespace of its own where only
loopback exists, with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST."""

import json
import os
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import fleet_numbers, timeless
from test_faults import SHORT_TOML

import sim
from sim.errors import BadInput
from sim.scenario.parse import parse_scenario

ROOT = Path(__file__).resolve().parent.parent
DIFFBOT = [sys.executable, "-m", "sim.cli"]
LISTENER = ROOT / "tests" / "ros2_listener.py"
PER_STEP = ("/clock", "/tf", "/odom", "/ground_truth/odom", "/cmd_vel", "/joint_states")


def isolated(script: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """A shell script run in a network namespace of its own (only loopback, brought up), ROS 2 kept to it."""
    rclpy = pytest.importorskip("rclpy")
    del rclpy
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-n", "true"]).returncode != 0:
        pytest.skip("no network namespaces here")
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "DIFFBOT_TRACEBACK": "1"}
    return subprocess.run(
        ["unshare", "-n", "sh", "-c", f"set -e; ip link set lo up; {script}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        cwd=ROOT,
    )


def heard_run(tmp_path: Path, run: str, names: tuple[str, ...] = ()) -> tuple[dict, dict]:
    """`run` (a shell command writing tmp_path/out) beside tests/ros2_listener.py subscribed to its topics (a
    fleet's under the robots' names), in a namespace of their own: the run's summary and what the listener heard."""
    listened, log, out = tmp_path / "heard.json", tmp_path / "listener.log", tmp_path / "out"
    script = f"""
{shlex.quote(sys.executable)} {shlex.quote(str(LISTENER))} {listened} {" ".join(names)} > {log} 2>&1 &
LISTENER=$!
for i in $(seq 200); do grep -q ready {log} && break; sleep 0.1; done
{run} --out {out}
sleep 1
kill -INT $LISTENER
wait $LISTENER
"""
    result = isolated(script)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads((out / "summary.json").read_text()), json.loads(listened.read_text())


def run_command(*args: str) -> str:
    return " ".join(shlex.quote(part) for part in [*DIFFBOT, "run", *args])


def test_a_node_in_another_process_hears_every_message_stamped_as_the_bag_and_the_numbers_are_the_runs(tmp_path):
    """A run of the short scenario with --ros2 and --rosbag while a listener node in another process subscribes: it
    hears every per-step message the summary counts (and the latched plan, though it came first), stamped rising and
    as the bag stamps them; and publishing feeds nothing back: the summary is the same run's in memory."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT_TOML)
    out = tmp_path / "out"
    summary, stamps = heard_run(
        tmp_path,
        run_command(str(scenario), "--ros2", "--set", "ros2.wait_subscribers=1", "--rosbag", "--record", "summary"),
    )
    published = summary["ros2"]["published"]
    for topic in PER_STEP:
        assert len(stamps[topic]) == published[topic] > 300, topic
    assert published["/plan"] == published["/tf_static"] == 1 and len(stamps["/plan"]) == len(stamps["/tf_static"]) == 1
    assert summary["ros2"]["commands"] == 0 and summary["reached_goal"]
    for topic in ("/clock", "/tf", "/odom"):
        live = stamps[topic]
        assert all(b > a for a, b in zip(live, live[1:])), topic
        assert live == bag_stamps(out / "rosbag", topic), topic
    plain = sim.run(parse_scenario(tomllib.loads(SHORT_TOML), "short.toml"), seed=0).summary
    assert plain["ros2"] is None
    assert timeless({**summary, "ros2": None, "rrd": None}) == timeless(plain)


def bag_stamps(bag: Path, topic: str) -> list[int]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        stamps = []
        for connection, _, data in reader.messages(connections=connections):
            message = reader.deserialize(data, connection.msgtype)
            if topic == "/clock":
                stamp = message.clock
            elif topic.startswith("/tf"):
                stamp = message.transforms[0].header.stamp
            else:
                stamp = message.header.stamp
            stamps.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
        return stamps


def test_without_rclpy_ros2_is_one_line_saying_how_to_install_it():
    """The extra missing (rclpy made unimportable): exit 2, one line, before anything is built."""
    code = "import sys; sys.modules['rclpy'] = None; from sim.cli import main; sys.exit(main(['run', 'paper_ideal', '--ros2']))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--ros2" in lines[0] and "pip install -e '.[ros2]'" in lines[0]


@pytest.mark.slow
def test_a_fleets_node_publishes_each_robots_topics_under_its_name_and_every_one_is_heard(tmp_path):
    """corridor_swap live: a listener subscribed to the world's topics and each robot's under its name (/east/odom)
    hears every message the summary counts, /clock once a control step, and the summary is the run's without it.
    Slow: the names are the bag's (tests/test_rosbag.py holds them), the delivery the robot alone's test above."""
    names = ("east", "west")
    run = run_command("corridor_swap", "--ros2", "--set", "ros2.wait_subscribers=1", "--record", "summary")
    summary, stamps = heard_run(tmp_path, run, names)
    published = summary["ros2"]["published"]
    assert set(published) >= {f"/{name}/odom" for name in names} and "/odom" not in published
    for topic, count in published.items():
        if topic in stamps:
            assert len(stamps[topic]) == count, topic
    per_robot = [published[f"/{name}/ground_truth/odom"] for name in names]
    assert published["/clock"] == max(per_robot) > 300 and published["/tf"] == sum(per_robot)
    plain = sim.run(sim.load_scenario("corridor_swap"), seed=0).summary
    assert fleet_numbers(summary, "ros2", "rrd") == fleet_numbers(plain, "ros2", "rrd")


def test_ros2_control_of_a_fleet_or_a_domain_out_of_range_is_bad_input():
    fleet = sim.load_scenario("corridor_swap")
    with pytest.raises(BadInput, match="--ros2-control"):
        sim.run(fleet, seed=0, ros2=True, ros2_control=True)
    with pytest.raises(BadInput, match="ros2.domain_id"):
        parse_scenario({**RAW, "ros2": {"domain_id": 999}}, "far.toml")
    with pytest.raises(BadInput, match="ros2.namespace"):
        parse_scenario({**RAW, "ros2": {"namespace": "no spaces"}}, "named.toml")


RAW = {
    "name": "short",
    "arena": {"size": [2.0, 1.5]},
    "start": {"x": 0.4, "y": 0.4, "theta_deg": 0.0},
    "goal": {"x": 1.2, "y": 0.4, "theta_deg": 0.0},
    "obstacles": [],
}


FOLLOWER = ROOT / "scripts" / "ros2_follower.py"


@pytest.mark.slow
def test_a_ros2_node_drives_the_robot_in_lockstep_the_same_twice_and_as_its_law_does_in_process(tmp_path):
    """scripts/ros2_follower.py on /cmd_vel: two runs give one summary, and the same pure pursuit run in process
    (tuio_controller.py's law, as a plug-in) ends within 1 mm of it (scripts/ros2_bench.py measures it on paper)."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT_TOML)
    plan, log = tmp_path / "plan.json", tmp_path / "follower.log"
    runs = "\n".join(
        run_command(str(scenario), "--ros2", "--ros2-control", "--record", "summary", "--out", str(tmp_path / name))
        for name in ("first", "second")
    )
    script = f"""
{" ".join(shlex.quote(part) for part in [*DIFFBOT, "plan", str(scenario)])} > {plan}
{shlex.quote(sys.executable)} {shlex.quote(str(FOLLOWER))} --plan {plan} > {log} 2>&1 &
FOLLOWER=$!
for i in $(seq 200); do grep -q ready {log} && break; sleep 0.1; done
{runs}
kill -INT $FOLLOWER
wait $FOLLOWER
"""
    result = isolated(script)
    assert result.returncode == 0, result.stderr[-3000:]
    first, second = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("first", "second"))
    assert first["reached_goal"] and first["controller"] == "Ros2Controller"
    assert first["ros2"]["commands"] == first["ros2"]["published"]["/odom"] > 100
    assert "/cmd_vel" not in first["ros2"]["published"]  # the controller's topic, not the run's
    assert timeless(first) == timeless(second)
    sys.path.insert(0, str(ROOT / "scripts"))
    from tuio_controller import PursuitController

    alone = sim.run(sim.load_scenario(str(scenario)), seed=0, controller=PursuitController()).summary
    assert abs(alone["final_error"]["position_m"] - first["final_error"]["position_m"]) < 1e-3


# The lockstep test's world: 0.4 m straight ahead, facing the way it goes (a few seconds of sim, each step a round
# trip; the goal's heading is the path's, which the follower takes without a plan file).
STRAIGHT_TOML = SHORT_TOML.replace("x = 2.0\ny = 1.4\ntheta_deg = -45.0", "x = 0.6\ny = 1.4\ntheta_deg = 90.0")


def test_a_ros2_node_drives_the_robot_to_its_goal_in_lockstep(tmp_path):
    """scripts/ros2_follower.py answers every step's /odom on /cmd_vel, and the run, which no longer publishes
    /cmd_vel itself, reaches its goal on those commands alone."""
    assert STRAIGHT_TOML != SHORT_TOML
    scenario = tmp_path / "straight.toml"
    scenario.write_text(STRAIGHT_TOML)
    log = tmp_path / "follower.log"  # the goal's heading is the path's last: no --plan needed
    script = f"""
{shlex.quote(sys.executable)} {shlex.quote(str(FOLLOWER))} > {log} 2>&1 &
FOLLOWER=$!
for i in $(seq 200); do grep -q ready {log} && break; sleep 0.1; done
{run_command(str(scenario), "--ros2", "--ros2-control", "--record", "summary", "--out", str(tmp_path / "run"))}
kill -INT $FOLLOWER
wait $FOLLOWER
"""
    result = isolated(script)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["reached_goal"] and summary["controller"] == "Ros2Controller"
    assert summary["ros2"]["commands"] == summary["ros2"]["published"]["/odom"] > 50
    assert "/cmd_vel" not in summary["ros2"]["published"] and summary["ros2"]["malformed"] == 0


GOAL_NODE = """
import math, signal, sys
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
rclpy.init()
node = rclpy.create_node("goal")
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
publisher = node.create_publisher(PoseStamped, sys.argv[4] if len(sys.argv) > 4 else "/goal_pose", qos)
goal = PoseStamped()
goal.header.frame_id = "map"
goal.pose.position.x, goal.pose.position.y = float(sys.argv[1]), float(sys.argv[2])
goal.pose.orientation.z, goal.pose.orientation.w = math.sin(float(sys.argv[3]) / 2), math.cos(float(sys.argv[3]) / 2)
publisher.publish(goal)
from rosgraph_msgs.msg import Clock
node.create_subscription(Clock, "/clock", lambda message: None, 10)  # so the run can wait for this node
stopping = []
signal.signal(signal.SIGINT, lambda *_: stopping.append(True))
print("ready", flush=True)
while not stopping:
    rclpy.spin_once(node, timeout_sec=0.05)
"""


def test_a_goal_on_goal_pose_replaces_the_scenarios_and_the_run_is_judged_by_it(tmp_path):
    """A node sends one /goal_pose, as RViz does: the robot replans to it from its estimate and stops on it; the
    summary's final error is against it."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT_TOML)
    node, log = tmp_path / "goal.py", tmp_path / "goal.log"
    node.write_text(GOAL_NODE)
    script = f"""
{shlex.quote(sys.executable)} {node} 1.0 2.2 0.5 > {log} 2>&1 &
GOAL=$!
for i in $(seq 200); do grep -q ready {log} && break; sleep 0.1; done
{run_command(str(scenario), "--ros2", "--set", "ros2.wait_subscribers=1", "--record", "summary", "--out", str(tmp_path / "run"))}
kill -INT $GOAL
wait $GOAL
"""
    result = isolated(script)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["ros2"]["goals"] == 1 and summary["ros2"]["goals_refused"] == 0
    assert summary["reached_goal"] and summary["final_error"]["position_m"] < 0.01
    assert summary["replans"] >= 1


@pytest.mark.slow
def test_a_goal_on_a_fleet_robots_goal_pose_is_that_robots(tmp_path):
    """/east/goal_pose in corridor_swap: east replans to it and is judged by it; west keeps its own."""
    node, log = tmp_path / "goal.py", tmp_path / "goal.log"
    node.write_text(GOAL_NODE)
    run = run_command("corridor_swap", "--ros2", "--set", "ros2.wait_subscribers=1", "--record", "summary")
    script = f"""
{shlex.quote(sys.executable)} {node} 1.0 0.6 0.0 /east/goal_pose > {log} 2>&1 &
GOAL=$!
for i in $(seq 200); do grep -q ready {log} && break; sleep 0.1; done
{run} --out {tmp_path / "run"}
kill -INT $GOAL
wait $GOAL
"""
    result = isolated(script)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["ros2"]["goals"] == 1 and summary["reached_goal"]
    east, west = summary["robots"]
    assert east["final_error"]["position_m"] < 0.01 and east["replans"] >= 1
    assert west["final_error"]["position_m"] < 0.01


def test_no_ros2_controller_coming_is_exit_1_in_one_line(tmp_path):
    """--ros2-control with no node on /cmd_vel: after --control-timeout, one line and exit 1 (the node shut down
    cleanly, no abort), nothing written."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT_TOML)
    out = tmp_path / "out"
    result = isolated(
        run_command(str(scenario), "--ros2", "--ros2-control", "--control-timeout", "1", "--out", str(out))
    )
    assert result.returncode == 1, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no node publishing /cmd_vel" in lines[0]
    assert not (out / "summary.json").exists()
