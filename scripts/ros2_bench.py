"""What the live ROS 2 face costs and does, measured (issue 42's figures; the ros2 extra):

1. scripts/ros2_follower.py drives a scenario in lockstep twice: one summary? and its final error beside the same
   pure pursuit run in process;
2. a listener node (tests/ros2_listener.py) hears every /clock, /tf and /odom the summary counts, stamped as the bag
   is; and a fleet's (--fleet, corridor_swap): every message of the world's and each robot's topics;
3. the loop's real-time factor with --ros2 (no images, then images at the record rate) against the run without it,
   the runs interleaved (their ratio is that of loop / bare physics: the physics is the same).

Every ROS 2 process runs in a network namespace of its own where only loopback exists: the script re-runs itself
under `unshare -n` unless it is in one already.

    .venv/bin/python scripts/ros2_bench.py [--scenario paper] [--repeats 3]
"""

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DIFFBOT = [sys.executable, "-m", "sim.cli"]
TIMINGS = {"plan_time_s", "wall_time_s", "real_time_factor", "timing"}


def isolated() -> bool:
    """Whether this process sees no network interface but loopback (`ip -o link`: /sys keeps the host's list)."""
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout.splitlines()
    return [line.split(":")[1].strip() for line in links] == ["lo"]


def timeless(document: dict) -> dict:
    return {k: (timeless(v) if isinstance(v, dict) else v) for k, v in document.items() if k not in TIMINGS}


def started(command: list[str], log: Path) -> subprocess.Popen:
    """A node in a process of its own, once it says it is ready."""
    process = subprocess.Popen(command, stdout=log.open("w"), stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 30
    while "ready" not in log.read_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    return process


def stopped(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGINT)
    process.wait(timeout=30)


def run(scenario: str, out: Path, *options: str) -> dict:
    subprocess.run([*DIFFBOT, "run", scenario, *options, "--out", str(out)], check=True, capture_output=True)
    return json.loads((out / "summary.json").read_text())


def follower(scenario: str, folder: Path) -> list[str]:
    plan = folder / "plan.json"
    plan.write_text(subprocess.run([*DIFFBOT, "plan", scenario], check=True, capture_output=True, text=True).stdout)
    node = started([sys.executable, str(ROOT / "scripts" / "ros2_follower.py"), "--plan", str(plan)], folder / "f.log")
    try:
        runs = [run(scenario, folder / f"follow{i}", "--ros2", "--ros2-control", "--record", "summary") for i in (1, 2)]
    finally:
        stopped(node)
    sys.path.insert(0, str(ROOT / "scripts"))
    from tuio_controller import PursuitController

    import sim

    alone = sim.run(sim.load_scenario(scenario), seed=0, controller=PursuitController()).summary
    first, second = runs
    return [
        f"follower, lockstep: {first['status']} / {second['status']}; the two summaries "
        f"{'the same' if timeless(first) == timeless(second) else 'DIFFER'}",
        f"  final error {1e3 * first['final_error']['position_m']:.3f} mm through ROS 2, "
        f"{1e3 * alone['final_error']['position_m']:.3f} mm in process (difference "
        f"{1e3 * abs(first['final_error']['position_m'] - alone['final_error']['position_m']):.3f} mm); "
        f"{first['ros2']['commands']} commands, {first['real_time_factor']}x real time in lockstep",
    ]


def heard(scenario: str, folder: Path) -> list[str]:
    listened = folder / "heard.json"
    node = started([sys.executable, str(ROOT / "tests" / "ros2_listener.py"), str(listened)], folder / "l.log")
    try:
        summary = run(scenario, folder / "heard", "--ros2", "--set", "ros2.wait_subscribers=1", "--rosbag")
    finally:
        stopped(node)
    stamps = json.loads(listened.read_text())
    from rosbags.highlevel import AnyReader

    rows = []
    with AnyReader([folder / "heard" / "rosbag"]) as reader:
        for topic in ("/clock", "/tf", "/odom"):
            connections = [c for c in reader.connections if c.topic == topic]
            bag = []
            for connection, _, data in reader.messages(connections=connections):
                message = reader.deserialize(data, connection.msgtype)
                if topic == "/clock":
                    stamp = message.clock
                elif topic == "/tf":
                    stamp = message.transforms[0].header.stamp
                else:
                    stamp = message.header.stamp
                bag.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
            live = stamps[topic]
            rows.append(
                f"listener: {topic} heard {len(live)} of {summary['ros2']['published'][topic]} published; stamps "
                f"{'rising' if all(b > a for a, b in zip(live, live[1:])) else 'NOT RISING'}, "
                f"{'the bag' + chr(39) + 's' if live == bag else 'NOT the bag' + chr(39) + 's'}"
            )
    return rows


def heard_fleet(scenario: str, folder: Path) -> list[str]:
    """A fleet's node: what a listener subscribed to each robot's topics under its name heard, of what was sent."""
    from sim.scenario.parse import load_scenario

    names = [robot.name for robot in load_scenario(scenario).robots]
    listened = folder / "fleet.json"
    node = started([sys.executable, str(ROOT / "tests" / "ros2_listener.py"), str(listened), *names], folder / "f.log")
    try:
        summary = run(scenario, folder / "fleet", "--ros2", "--set", "ros2.wait_subscribers=1", "--record", "summary")
    finally:
        stopped(node)
    stamps = json.loads(listened.read_text())
    published = summary["ros2"]["published"]
    counted = {topic: count for topic, count in published.items() if topic in stamps}
    whole = sum(len(stamps[topic]) == count for topic, count in counted.items())
    return [
        f"fleet {scenario} ({', '.join(names)}): {whole} of {len(counted)} topics heard whole, "
        f"{sum(len(stamps[t]) for t in counted)} of {sum(counted.values())} messages "
        f"(/clock {len(stamps['/clock'])}, /tf {len(stamps['/tf'])})"
    ]


def cost(scenario: str, folder: Path, repeats: int) -> list[str]:
    variants = {
        "without --ros2": (),
        "--ros2, no images": ("--ros2", "--set", "ros2.images=false"),
        "--ros2, images": ("--ros2",),
    }
    factors: dict[str, list[float]] = {name: [] for name in variants}
    for i in range(repeats):
        for name, options in variants.items():
            out = folder / f"cost{i}_{len(factors[name])}_{len(options)}"
            factors[name].append(run(scenario, out, *options, "--record", "summary")["real_time_factor"])
    base = statistics.median(factors["without --ros2"])
    rows = [f"real-time factor, median of {repeats} interleaved, --record summary:"]
    for name, values in factors.items():
        rows.append(
            f"  {name:20s} {statistics.median(values):6.2f}x  ({statistics.median(values) / base:.2f} of the run without)"
        )
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--fleet", default="corridor_swap", help="the fleet whose topics a listener hears")
    args = parser.parse_args()
    if not isolated() and not os.environ.get("DIFFBOT_ISOLATED"):
        if shutil.which("unshare") is None:
            print("ros2_bench: needs `unshare -n` (a network namespace of its own)", file=sys.stderr)
            return 2
        script = f"ip link set lo up && exec {sys.executable} {Path(__file__).resolve()} " + " ".join(sys.argv[1:])
        env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "DIFFBOT_ISOLATED": "1"}
        return subprocess.run(["unshare", "-n", "sh", "-c", script], env=env, cwd=ROOT).returncode
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        rows = [f"scenario {args.scenario}, seed 0"]
        rows += follower(args.scenario, folder)
        rows += heard(args.scenario, folder)
        rows += heard_fleet(args.fleet, folder)
        rows += cost(args.scenario, folder, args.repeats)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
