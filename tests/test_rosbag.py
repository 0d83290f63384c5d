"""A run as a ROS 2 bag (`--rosbag`, the rosbag extra): read back by two independent readers (rosbags, and mcap
with mcap-ros2-support), against the run's own summary and recording."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import rrd
from conftest import fleet_numbers, short_scenario, timeless
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from test_faults import SLOW_TOML, default_sigint

from sim.loop.experiment import run
from sim.outputs import cdr
from sim.outputs.recording import position_spread
from sim.outputs.rosbag import TOPICS
from sim.scenario.parse import load_scenario

DIFFBOT = [sys.executable, "-m", "sim.cli"]
STORE = get_typestore(Stores.ROS2_JAZZY)
OPEN = Path(__file__).resolve().parent.parent / "models" / "scenarios" / "open.toml"


def read_bag(folder: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message by topic, in the file's order, as (log time in ns, message), read by rosbags."""
    topics: dict[str, list] = {}
    with Reader(folder) as reader:
        for connection, stamp, raw in reader.messages():
            topics.setdefault(connection.topic, []).append((stamp, STORE.deserialize_cdr(raw, connection.msgtype)))
    return topics


def mcap_counts(folder: Path) -> tuple[Counter, dict[str, str]]:
    """Messages per topic and each topic's schema as the mcap library decodes them, beside rosbags."""
    counts, schemas = Counter(), {}
    (path,) = folder.glob("*.mcap")
    with path.open("rb") as stream:
        for schema, channel, _, decoded in make_reader(
            stream, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            counts[channel.topic] += 1
            schemas[channel.topic] = schema.name
            assert decoded is not None
    return counts, schemas


def seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


@pytest.fixture(scope="module")
def bagged(tmp_path_factory):
    """The short scenario (seed 1, as conftest's short_run) with its recording and its bag: (folder, summary)."""
    out = tmp_path_factory.mktemp("bagged")
    return out, run(short_scenario(), seed=1, out=out, rosbag=True).summary


def test_the_bag_is_the_same_to_two_readers_and_holds_every_contract_topic(bagged):
    out, _ = bagged
    assert sorted(p.name for p in out.iterdir()) == ["plan.png", "rosbag", "run.rrd", "summary.json"]
    assert sorted(p.name for p in (out / "rosbag").iterdir()) == ["metadata.yaml", "rosbag.mcap"]
    topics = read_bag(out / "rosbag")
    counts, schemas = mcap_counts(out / "rosbag")
    assert counts == Counter({topic: len(messages) for topic, messages in topics.items()})
    assert set(topics) == set(TOPICS)
    assert schemas == TOPICS
    per_step = len(topics["/clock"])
    assert per_step > 100
    assert len(topics["/ground_truth/odom"]) == len(topics["/cmd_vel"]) == len(topics["/joint_states"]) == per_step
    assert len(topics["/tf"]) == per_step  # the wheels every step, the estimate's transform with them once known
    assert sum(len(m.transforms) == 3 for _, m in topics["/tf"]) == len(topics["/odom"])


def test_the_bag_agrees_with_the_summary_and_the_recording(bagged):
    """The last ground-truth pose gives summary.json's final error to 1 mm (it is the same state); every /tf and
    /odom stamp is sim time, monotone, and logged at its stamp; the images are the recording's full frames."""
    out, summary = bagged
    topics = read_bag(out / "rosbag")
    truth = topics["/ground_truth/odom"][-1][1].pose.pose
    goal = short_scenario().goal
    error = math.hypot(truth.position.x - goal.x, truth.position.y - goal.y)
    assert abs(error - summary["final_error"]["position_m"]) < 1e-3
    heading = 2 * math.atan2(truth.orientation.z, truth.orientation.w)
    heading_error = abs(math.degrees(math.remainder(heading - goal.theta, 2 * math.pi)))
    assert abs(heading_error - summary["final_error"]["heading_deg"]) < 0.01
    assert seconds(topics["/clock"][-1][1].clock) == pytest.approx(summary["sim_time_s"], abs=0.02)
    for topic in ("/tf", "/odom", "/ground_truth/odom", "/clock", "/camera/image_raw"):
        stamps = []
        for logged, message in topics[topic]:
            if topic == "/tf":  # every transform of a message at its stamp
                (stamp,) = {(t.header.stamp.sec, t.header.stamp.nanosec) for t in message.transforms}
            else:
                stamp = message.clock if topic == "/clock" else message.header.stamp
                stamp = stamp.sec, stamp.nanosec
            assert logged == stamp[0] * 1_000_000_000 + stamp[1]
            stamps.append(logged)
        assert np.all(np.diff(stamps) >= 0), topic
    images = topics["/camera/image_raw"]
    assert len(images) == rrd.rows_with(out / "run.rrd", "/world/camera/image", "EncodedImage:blob") > 5
    first = images[0][1]
    # What the decoder read: grey, even from the short scenario's ideal camera (the recording shows its RGB render).
    assert (first.width, first.height, first.encoding, first.step) == (640, 480, "mono8", 640)
    assert len(first.data) == 640 * 480 and first.data.std() > 10
    info = topics["/camera/camera_info"]
    assert [m.header.stamp for _, m in info] == [m.header.stamp for _, m in images]
    K = info[0][1].k.reshape(3, 3)
    assert K[0, 0] > 300 and K[2, 2] == 1.0 and info[0][1].distortion_model == "plumb_bob"


def test_the_estimate_carries_the_filters_covariance_and_the_frames_form_one_tree(bagged):
    out, _ = bagged
    topics = read_bag(out / "rosbag")
    odom = topics["/odom"][-1][1]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    covariance = odom.pose.covariance.reshape(6, 6)
    planar = covariance[np.ix_([0, 1, 5], [0, 1, 5])]
    assert np.allclose(planar, planar.T) and np.all(np.linalg.eigvalsh(planar) > 0)
    # The spread the recording shows for the last estimate is this covariance's.
    _, spread = rrd.scalars(out / "run.rrd", "/estimate/fused_position_std")
    assert position_spread(planar) == pytest.approx(spread[-1], rel=1e-9)
    (static,) = [m for _, m in topics["/tf_static"]]
    edges = {(t.header.frame_id, t.child_frame_id) for t in static.transforms}
    for _, message in topics["/tf"]:
        edges |= {(t.header.frame_id, t.child_frame_id) for t in message.transforms}
    assert edges == {
        ("map", "odom"),
        ("map", "camera"),
        ("odom", "base_link"),
        ("base_link", "wheel_left_link"),
        ("base_link", "wheel_right_link"),
    }
    camera = next(t for t in static.transforms if t.child_frame_id == "camera").transform
    assert camera.translation.z == pytest.approx(3.0, abs=0.05)  # over the arena, its optical axis down
    q = camera.rotation
    assert abs(q.x) == pytest.approx(1.0, abs=0.01) or abs(q.y) == pytest.approx(1.0, abs=0.01)
    (plan,) = [m for _, m in topics["/plan"]]
    assert plan.header.frame_id == "map" and len(plan.poses) > 10
    (markers,) = [m for _, m in topics["/obstacles"]]
    assert [(m.type, m.scale.x) for m in markers.markers] == [(3, pytest.approx(0.3))]
    joints = topics["/joint_states"][-1][1]
    assert list(joints.name) == ["wheel_left", "wheel_right"] and len(joints.effort) == 2


def test_the_bag_does_not_change_the_run(bagged, short_run):
    """The same scenario and seed with and without the bag: the same summary, number for number."""
    assert timeless(bagged[1]) == timeless(short_run[1])
    # The bag's own wall time is the run's to report: some, and none without a bag.
    assert 0.0 < bagged[1]["timing"]["rosbag_s"] < bagged[1]["wall_time_s"]
    assert short_run[1]["timing"]["rosbag_s"] == 0.0


def test_a_moving_world_bag_has_its_obstacles_appear_and_move(tmp_path):
    """With --record summary the bag alone is written; a mover that appears late is deleted until it appears,
    then added where it is at each recorded frame."""
    scenario = tmp_path / "moving.toml"
    scenario.write_text(
        SLOW_TOML.replace("cruise_speed = 0.05", "cruise_speed = 0.3")
        + '[[obstacles]]\nradius = 0.1\nmotion = [[0.0, 3.4, 0.3], [4.0, 3.4, 2.7]]\nrepeat = "pingpong"\n'
        + "appears_s = 1.0\n"
    )
    out = tmp_path / "out"
    done = subprocess.run(
        [*DIFFBOT, "run", str(scenario), "--out", str(out), "--quiet", "--record", "summary", "--rosbag"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["rosbag", "summary.json"]
    topics = read_bag(out / "rosbag")
    moving = [(seconds(m.markers[-1].header.stamp), m.markers[-1]) for _, m in topics["/obstacles"][1:]]
    assert len(moving) > 3
    assert all(marker.action == 2 for t, marker in moving if t < 1.0 - 1e-9)
    shown = [(t, marker) for t, marker in moving if t > 1.0 + 1e-9]
    assert shown and all(marker.action == 0 and marker.id == 1 for _, marker in shown)
    ys = [marker.pose.position.y for _, marker in shown]
    assert max(ys) - min(ys) > 0.2  # it moved
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["rrd"] is None


def test_a_signal_mid_run_closes_the_bag_as_it_closes_the_recording(tmp_path):
    """SIGTERM while the bag is written: exit 143, one line; run.interrupted.rrd and rosbag.interrupted/, each
    closed and readable; nothing that looks like a whole run."""
    scenario = tmp_path / "slow.toml"
    scenario.write_text(SLOW_TOML)
    out = tmp_path / "out"
    process = subprocess.Popen(
        [*DIFFBOT, "run", str(scenario), "--out", str(out), "--quiet", "--rosbag"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    partial = out / ".rosbag.partial" / "rosbag" / "rosbag.mcap"
    deadline = time.monotonic() + 120
    # The loop is running once its per-step messages reach the file (the writer's header and static topics are
    # a few kilobytes).
    while not (partial.exists() and partial.stat().st_size > 200_000):
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.02)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 143 and "Traceback" not in stderr, stderr
    assert sorted(p.name for p in out.iterdir()) == ["rosbag.interrupted", "run.interrupted.rrd"]
    topics = read_bag(out / "rosbag.interrupted")
    counts, _ = mcap_counts(out / "rosbag.interrupted")
    assert counts == Counter({topic: len(messages) for topic, messages in topics.items()})
    assert len(topics["/clock"]) > 10


def test_a_bag_that_cannot_be_written_is_exit_1_naming_it(tmp_path):
    """Files limited to 256 kB in the run's process (RLIMIT_FSIZE, SIGXFSZ ignored): the bag's write fails mid-run;
    exit 1, one line naming the bag, no summary, no bag left behind."""
    import resource

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (256_000, 256_000))

    scenario = tmp_path / "slow.toml"
    scenario.write_text(SLOW_TOML)
    out = tmp_path / "out"
    done = subprocess.run(
        [*DIFFBOT, "run", str(scenario), "--out", str(out), "--quiet", "--record", "summary", "--rosbag"],
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=limited,
    )
    assert done.returncode == 1, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot write the ROS 2 bag" in lines[0] and "File too large" in lines[0], lines
    assert list(out.iterdir()) == []


def test_without_the_extra_rosbag_is_one_line_saying_how_to_install_it(tmp_path):
    """rosbags shadowed by a stand-in that raises ImportError: run, sweep and suite refuse --rosbag, exit 2, before
    anything is written."""
    shadow = tmp_path / "shadow" / "rosbags"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('No module named rosbags (shadowed by the test)')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shadow.parent), *sys.path])}
    for command in (
        ["run", "open", "--out", str(tmp_path / "run")],
        ["sweep", "open", "--out", str(tmp_path / "sweep")],
        ["suite", str(OPEN), "--out", str(tmp_path / "suite")],
    ):
        done = subprocess.run([*DIFFBOT, *command, "--rosbag"], capture_output=True, text=True, timeout=120, env=env)
        assert done.returncode == 2, done.stderr
        assert (
            done.stderr.strip() == "diffbot: --rosbag needs the optional rosbags extra, not installed here: "
            "pip install -e '.[rosbag]'"
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shadow"]


def test_a_suite_keeps_each_runs_bag_in_its_out_folder(tmp_path):
    done = subprocess.run(
        [*DIFFBOT, "suite", str(OPEN), "--out", str(tmp_path / "suite"), "--rosbag"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / "suite" / "open_s0").iterdir()) == ["rosbag", "summary.json"]
    assert len(read_bag(tmp_path / "suite" / "open_s0" / "rosbag")["/clock"]) > 100
    refused = subprocess.run([*DIFFBOT, "suite", str(OPEN), "--rosbag"], capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "--rosbag needs --out" in refused.stderr


def test_each_packed_message_is_byte_for_byte_what_rosbags_serializes():
    """The per-step topics are packed directly (sim/outputs/cdr.py): the same bytes as rosbags' own serializer
    gives for the same message, alignment padding included."""
    T = STORE.types
    rng = np.random.default_rng(5)
    sec, nanosec = 12, 345_678_901

    def stamp():
        return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)

    def header(frame):
        return T["std_msgs/msg/Header"](stamp=stamp(), frame_id=frame)

    def vector(v):
        return T["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])

    def quaternion(q):
        return T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])

    pose, twist = rng.normal(size=7), rng.normal(size=6)
    covariances = rng.normal(size=(2, 36))
    odometry = T["nav_msgs/msg/Odometry"](
        header=header("odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=pose[0], y=pose[1], z=pose[2]), orientation=quaternion(pose[3:])
            ),
            covariance=covariances[0],
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=vector(twist[:3]), angular=vector(twist[3:])),
            covariance=covariances[1],
        ),
    )
    packed = cdr.odometry("odom", "base_link").pack([sec, nanosec, *pose, *covariances[0], *twist, *covariances[1]])
    assert packed == STORE.serialize_cdr(odometry, "nav_msgs/msg/Odometry")

    frames = [("base_link", "wheel_left_link"), ("base_link", "wheel_right_link")]
    values = rng.normal(size=(2, 7))
    message = T["tf2_msgs/msg/TFMessage"](
        transforms=[
            T["geometry_msgs/msg/TransformStamped"](
                header=header(parent),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](translation=vector(v[:3]), rotation=quaternion(v[3:])),
            )
            for (parent, child), v in zip(frames, values)
        ]
    )
    packed = cdr.transforms(frames).pack([x for v in values for x in (sec, nanosec, *v)])
    assert packed == STORE.serialize_cdr(message, "tf2_msgs/msg/TFMessage")

    message = T["geometry_msgs/msg/TwistStamped"](
        header=header("base_link"),
        twist=T["geometry_msgs/msg/Twist"](linear=vector(twist[:3]), angular=vector(twist[3:])),
    )
    assert cdr.twist_stamped("base_link").pack([sec, nanosec, *twist]) == STORE.serialize_cdr(
        message, "geometry_msgs/msg/TwistStamped"
    )

    joints = rng.normal(size=(3, 2))
    message = T["sensor_msgs/msg/JointState"](
        header=header(""), name=["wheel_left", "wheel_right"], position=joints[0], velocity=joints[1], effort=joints[2]
    )
    packed = cdr.joint_state(["wheel_left", "wheel_right"]).pack([sec, nanosec, *joints.ravel()])
    assert packed == STORE.serialize_cdr(message, "sensor_msgs/msg/JointState")

    assert cdr.clock().pack([sec, nanosec]) == STORE.serialize_cdr(
        T["rosgraph_msgs/msg/Clock"](clock=stamp()), "rosgraph_msgs/msg/Clock"
    )

    pixels = rng.integers(0, 256, size=(3, 5), dtype=np.uint8)
    message = T["sensor_msgs/msg/Image"](
        header=header("camera"), height=3, width=5, encoding="mono8", is_bigendian=0, step=5, data=pixels.ravel()
    )
    packed = cdr.image_head("camera", 3, 5, "mono8", 1).pack([sec, nanosec]) + pixels.tobytes()
    assert packed == STORE.serialize_cdr(message, "sensor_msgs/msg/Image")
    with pytest.raises(ValueError, match="takes 2 values"):
        cdr.clock().pack([1])


def test_a_suite_kept_in_one_folder_refuses_two_scenarios_of_one_name(cli, tmp_path):
    for copy in ("a.toml", "b.toml"):
        (tmp_path / copy).write_text(OPEN.read_text())
    code, _, stderr = cli("suite", str(tmp_path / "a.toml"), str(tmp_path / "b.toml"), "--out", str(tmp_path / "o"))
    assert code == 2 and "two scenarios are named as 'open'" in stderr.strip().splitlines()[-1]
    assert not (tmp_path / "o").exists()


def test_a_bag_that_cannot_be_written_is_named_and_nothing_is_left(tmp_path, monkeypatch, capsys):
    """The disk fills while the bag is written: exit 1, the last line names out/rosbag (where it would have been), and
    the folder keeps nothing, no run.interrupted.rrd (the run was not interrupted: it failed)."""
    from rosbags.rosbag2 import Writer

    from sim.cli import main

    written, write = [0], Writer.write

    def full_disk(self, *args, **kwargs):
        written[0] += 1
        if written[0] == 300:
            raise OSError(28, "No space left on device")
        return write(self, *args, **kwargs)

    monkeypatch.setattr(Writer, "write", full_disk)
    out = tmp_path / "out"
    assert main(["run", "open", "--rosbag", "--out", str(out), "--quiet"]) == 1
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"{out / 'rosbag'}: cannot write the ROS 2 bag (No space left on device)" in last
    assert not out.exists() or [p.name for p in out.iterdir()] == []


def test_a_fleets_bag_has_each_robots_topics_and_frames_under_its_name_and_changes_nothing(tmp_path):
    """corridor_swap with --rosbag: the world's topics once (/clock a control step, whoever is still running), each
    robot's under its name, its frames prefixed in one tree on the one /tf, each robot's last true pose its final
    error in the summary; and the summary is the run's without the bag."""
    fleet = load_scenario("corridor_swap")
    names = [r.name for r in fleet.robots]
    summary = run(fleet, seed=0, out=tmp_path / "bagged", record="summary", rosbag=True).summary
    topics = read_bag(tmp_path / "bagged" / "rosbag")
    world = {"/clock", "/tf", "/tf_static", "/obstacles", "/camera/image_raw", "/camera/camera_info"}
    own = {"/odom", "/ground_truth/odom", "/cmd_vel", "/joint_states", "/plan"}
    assert set(topics) == world | {f"/{name}{topic}" for name in names for topic in own}
    clock = [seconds(m.clock) for _, m in topics["/clock"]]
    assert np.all(np.diff(clock) > 0) and clock[-1] == pytest.approx(summary["sim_time_s"], abs=0.02)
    per_robot = [len(topics[f"/{name}/ground_truth/odom"]) for name in names]
    assert max(per_robot) == len(clock) and len(topics["/tf"]) == sum(per_robot)
    (static,) = [m for _, m in topics["/tf_static"]]
    edges = {(t.header.frame_id, t.child_frame_id) for t in static.transforms}
    for _, message in topics["/tf"]:
        edges |= {(t.header.frame_id, t.child_frame_id) for t in message.transforms}
    tree = {("map", "camera")}
    for name in names:
        tree |= {("map", f"{name}/odom"), (f"{name}/odom", f"{name}/base_link")}
        tree |= {(f"{name}/base_link", f"{name}/wheel_{side}_link") for side in ("left", "right")}
    assert edges == tree
    for name, robot, entry in zip(names, fleet.robots, summary["robots"]):
        odom = topics[f"/{name}/odom"][-1][1]
        assert (odom.header.frame_id, odom.child_frame_id) == (f"{name}/odom", f"{name}/base_link")
        truth = topics[f"/{name}/ground_truth/odom"][-1][1].pose.pose.position
        error = math.hypot(truth.x - robot.goal.x, truth.y - robot.goal.y)
        assert entry["name"] == name and abs(error - entry["final_error"]["position_m"]) < 1e-3
        assert topics[f"/{name}/plan"][0][1].header.frame_id == "map"
    plain = run(fleet, seed=0).summary
    assert fleet_numbers(summary, "rrd") == fleet_numbers(plain, "rrd")
