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
from pathlib import Path

import pytest
from conftest import timeless
from test_faults import SHORT_TOML

import sim
from sim.errors import BadInput
from sim.scenario.parse import parse_scenario

ROOT = Path(__file__).resolve().parent.parent
DIFFBOT = [sys.executable, "-m", "sim.cli"]
LISTENER = ROOT / "tests" / "ros2_listener.py"
PER_STEP = ("/clock", "/odom", "/ground_truth/odom", "/cmd_vel", "/joint_states")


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


def run_command(*args: str) -> str:
    return " ".join(shlex.quote(part) for part in [*DIFFBOT, "run", *args])


@pytest.fixture(scope="module")
def heard(tmp_path_factory):
    """A run of `paper_ideal` with --ros2 and --rosbag while a listener node in another process subscribes."""
    folder = tmp_path_factory.mktemp("ros2")
    listened, log = folder / "heard.json", folder / "listener.log"
    script = f"""
{shlex.quote(sys.executable)} {shlex.quote(str(LISTENER))} {listened} > {log} 2>&1 &
LISTENER=$!
for i in $(seq 200); do grep -q ready {log} && break; sleep 0.1; done
{run_command("paper_ideal", "--ros2", "--set", "ros2.wait_subscribers=1", "--rosbag", "--out", str(folder / "out"))}
sleep 1
kill -INT $LISTENER
wait $LISTENER
"""
    result = isolated(script)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((folder / "out" / "summary.json").read_text())
    return summary, json.loads(listened.read_text()), folder / "out" / "rosbag"


def bag_stamps(bag: Path, topic: str) -> list[int]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        stamps = []
        for connection, _, data in reader.messages(connections=connections):
            message = reader.deserialize(data, connection.msgtype)
            stamp = message.clock if topic == "/clock" else message.header.stamp
            stamps.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
        return stamps


def test_a_node_in_another_process_hears_every_message_the_summary_counts(heard):
    summary, stamps, _ = heard
    published = summary["ros2"]["published"]
    for topic in PER_STEP:
        assert len(stamps[topic]) == published[topic] > 1000, topic
    assert published["/plan"] == 1 and len(stamps["/plan"]) == 1  # latched: heard though it came first
    assert summary["ros2"]["commands"] == 0 and summary["reached_goal"]


def test_the_live_stamps_rise_and_are_the_bags(heard):
    _, stamps, bag = heard
    for topic in ("/clock", "/odom"):
        live = stamps[topic]
        assert all(b > a for a, b in zip(live, live[1:])), topic
        assert live == bag_stamps(bag, topic), topic


def test_with_ros2_and_nothing_subscribed_the_summary_is_the_runs_without_it(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT_TOML)
    script = f"""
{run_command(str(scenario), "--ros2", "--record", "summary", "--out", str(tmp_path / "live"))}
{run_command(str(scenario), "--record", "summary", "--out", str(tmp_path / "plain"))}
"""
    result = isolated(script)
    assert result.returncode == 0, result.stderr[-3000:]
    live, plain = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("live", "plain"))
    assert live.pop("ros2")["published"]["/clock"] > 0 and plain.pop("ros2") is None
    assert timeless(live) == timeless(plain)


def test_without_rclpy_ros2_is_one_line_saying_how_to_install_it():
    """The extra missing (rclpy made unimportable): exit 2, one line, before anything is built."""
    code = "import sys; sys.modules['rclpy'] = None; from sim.cli import main; sys.exit(main(['run', 'paper_ideal', '--ros2']))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--ros2" in lines[0] and "pip install -e '.[ros2]'" in lines[0]


def test_a_fleet_or_a_domain_out_of_range_is_bad_input():
    fleet = sim.load_scenario("corridor_swap")
    with pytest.raises(BadInput, match="--ros2"):
        sim.run(fleet, seed=0, ros2=True)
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
