"""TUIO 1.1 out: a third-party client (python-tuio) reads the run's stream as it would reacTIVision's."""

import math
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from conftest import SHORT, scenario_dict, short_scenario
from pythonosc.osc_server import BlockingOSCUDPServer
from pythontuio import TuioClient, TuioListener

import sim
from sim.camera.board import calibrate_camera
from sim.camera.calibration import read_calibration, write_calibration
from sim.links.tuio import TuioStream
from sim.scenario.model import ScenarioError
from sim.scenario.parse import parse_scenario
from sim.world.build import board_scene, build_model
from sim.world.robot import robot_params

DIFFBOT = [sys.executable, "-m", "sim.cli"]


class Recorder(TuioListener):
    """Every object update python-tuio reports, in order."""

    def __init__(self) -> None:
        self.updates: list[tuple[int, int, tuple, tuple]] = []

    def add_tuio_object(self, obj) -> None:
        self.updates.append((obj.session_id, obj.class_id, tuple(obj.position), tuple(obj.velocity)))

    update_tuio_object = add_tuio_object


class DecodedFrames:
    """A frame sink beside the stream: what the loop delivered, in order."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, dict]] = []

    def frame(self, exposure_time: float, tags: dict) -> None:
        self.frames.append((exposure_time, {k: v.copy() for k, v in tags.items()}))

    def close(self) -> None:
        pass


def floor_point(calibration, position, plate_height: float) -> np.ndarray:
    """A normalised TUIO position on the plate's plane, with the calibration file alone (as a lab's client)."""
    pixel = np.asarray(position) * [calibration.width, calibration.height] - 0.5
    return calibration.camera_model().intersect_plane(pixel[None], plate_height)[0, :2]


@pytest.fixture(scope="module")
def streamed(tmp_path_factory):
    """A short run streamed to python-tuio's TuioClient on loopback, beside the loop's own decoded frames."""
    scenario = short_scenario()
    client = TuioClient(("127.0.0.1", 0))
    recorder = Recorder()
    client.add_listener(recorder)
    fseq: list[int] = []
    client.map("/tuio/2Dobj", lambda address, kind, *args: fseq.append(args[0]) if kind == "fseq" else None)
    BlockingOSCUDPServer.__init__(client, ("127.0.0.1", 0), client)
    # The client's thread shares this process's GIL with the run it listens to, and under load falls behind it: a
    # bundle lost to a full receive buffer would be the test's loss, not the stream's. Room for every bundle of the
    # run (about 220, under 1 kB each as the kernel counts them; Linux caps this at net.core.rmem_max).
    client.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    serving = threading.Thread(target=client.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    serving.start()
    port = client.server_address[1]
    decoded = DecodedFrames()
    result = _run_with_sink(
        parse_scenario(scenario_dict(**SHORT, tuio={"address": f"127.0.0.1:{port}"}), "s.toml"), decoded
    )
    # The run has sent every bundle; the client's thread may not have read the last ones yet (it lost one to an early
    # shutdown on a busy machine): wait until it has one fseq per frame sent, for at most 30 s.
    deadline = time.monotonic() + 30.0
    while len(fseq) < len(decoded.frames) and time.monotonic() < deadline:
        time.sleep(0.01)
    client.shutdown()
    client.server_close()
    calibration = calibrate_camera(board_scene(scenario.world), scenario.camera)
    path = tmp_path_factory.mktemp("tuio") / "camera.yaml"
    write_calibration(path, calibration)
    return result, decoded, recorder, fseq, read_calibration(path)


def _run_with_sink(scenario, sink):
    """sim.run, with one more frame sink on the simulation it makes."""
    import sim.loop.loops as loops

    made = loops.Simulation

    class Watched(made):
        def __init__(self, *args, frame_sinks=(), **kwargs):
            super().__init__(*args, frame_sinks=(*frame_sinks, sink), **kwargs)

    loops.Simulation = Watched
    try:
        return sim.run(scenario, seed=0)
    finally:
        loops.Simulation = made


def test_a_tuio_client_gets_one_set_per_decoded_frame_and_fseq_rises(streamed):
    result, decoded, recorder, fseq, _ = streamed
    detected = result.summary["pose_estimate"]["detected"]
    assert len(recorder.updates) == detected == sum(1 for _, tags in decoded.frames if tags)
    assert {class_id for _, class_id, _, _ in recorder.updates} == {0}
    assert len(fseq) == len(decoded.frames) and all(b > a for a, b in zip(fseq, fseq[1:]))


def test_the_streamed_position_is_the_decoded_pose_through_the_calibration(streamed):
    """De-normalised with the calibration file alone, within 1 mm of the loop's decoded pose."""
    result, decoded, recorder, _, calibration = streamed
    poses = [tags for _, tags in decoded.frames if tags]
    plate_height = robot_params(build_model(short_scenario().world)).plate_height
    for (_, _, position, _), tags in zip(recorder.updates, poses):
        ours = floor_point(calibration, position, plate_height)
        decoded_centre = calibration.camera_model().intersect_plane(tags[0], plate_height)[:, :2].mean(axis=0)
        assert np.hypot(*(ours - decoded_centre)) < 1e-3


def test_the_streamed_velocity_is_the_finite_difference_of_positions(streamed):
    """X, Y within 5 % of the positions' difference over the frame interval, wherever the tag moves."""
    _, decoded, recorder, _, _ = streamed
    times = [t for t, tags in decoded.frames if tags]
    checked = 0
    for k in range(1, len(recorder.updates)):
        (s0, _, p0, _), (s1, _, p1, v1) = recorder.updates[k - 1], recorder.updates[k]
        difference = (np.array(p1) - np.array(p0)) / (times[k] - times[k - 1])
        if s0 != s1 or np.linalg.norm(difference) < 0.02:
            continue
        assert np.linalg.norm(np.array(v1) - difference) <= 0.05 * np.linalg.norm(difference)
        checked += 1
    assert checked > 20


def test_a_tag_lost_and_found_gets_a_new_session():
    stream = TuioStream(("127.0.0.1", 9), 640, 480)
    corners = np.array([[100.0, 100.0], [120.0, 100.0], [120.0, 120.0], [100.0, 120.0]])
    stream.frame(0.0, {0: corners})
    stream.frame(1 / 30, {0: corners + 1.0})
    first = stream.sessions[0].session_id
    assert stream.sessions[0].velocity[0] == pytest.approx(30 / 640)
    stream.frame(2 / 30, {})
    stream.frame(3 / 30, {0: corners})
    assert stream.sessions[0].session_id == first + 1 and stream.fseq == 4
    assert math.isclose(stream.sessions[0].angle, 0.0, abs_tol=1e-12)
    stream.close()


@pytest.mark.parametrize("address", ["nowhere", "127.0.0.1:0", "127.0.0.1:99999", "no-such-host.invalid:3333"])
def test_a_bad_tuio_address_is_exit_2_with_one_line(address, tmp_path):
    result = subprocess.run(
        [*DIFFBOT, "run", "open", "--out", str(tmp_path / "out"), "--tuio", address], capture_output=True, text=True
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "tuio" in lines[0] and "Traceback" not in result.stderr
    assert not (tmp_path / "out" / "summary.json").exists()


def test_a_bad_tuio_table_is_bad_input_naming_the_field():
    with pytest.raises(ScenarioError, match="tuio.address"):
        parse_scenario(scenario_dict(tuio={"address": "localhost"}), "t.toml")
