"""An external controller in the loop: the example TUIO controller drives runs through the wire, in lockstep."""

import json
import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import timeless
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from sim.cli import main
from sim.links.external import ExternalController

ROOT = Path(__file__).resolve().parents[1]
DIFFBOT = [sys.executable, "-m", "sim.cli"]
CONTROLLER = [sys.executable, str(ROOT / "scripts" / "tuio_controller.py")]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wired_run(
    name: str, folder: Path, *controller_args: str, junk: int = 0, run_args: tuple = ()
) -> tuple[subprocess.CompletedProcess, dict]:
    """`diffbot run NAME --tuio --control` with scripts/tuio_controller.py on the other end of both; with junk,
    that many malformed datagrams thrown at the control port while it runs."""
    folder.mkdir(parents=True, exist_ok=True)
    calibration, plan = folder / "camera.yaml", folder / "plan.json"
    if not calibration.exists():
        subprocess.run([*DIFFBOT, "calibrate", name, "--out", str(calibration)], check=True, capture_output=True)
        plan.write_text(subprocess.run([*DIFFBOT, "plan", name], check=True, capture_output=True, text=True).stdout)
    tuio_port, control_port = free_port(), free_port()
    controller = subprocess.Popen(
        [
            *CONTROLLER,
            "--plan",
            str(plan),
            "--calibration",
            str(calibration),
            "--tuio-port",
            str(tuio_port),
            "--run",
            f"127.0.0.1:{control_port}",
            *controller_args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    thrower = threading.Thread(target=_throw_junk, args=(control_port, junk), daemon=True) if junk else None
    if thrower:
        thrower.start()
    out = folder / f"out-{time.monotonic_ns()}"
    run = subprocess.run(
        [
            *DIFFBOT,
            "run",
            name,
            "--out",
            str(out),
            "--record",
            "summary",
            "--tuio",
            f"127.0.0.1:{tuio_port}",
            "--control",
            f"127.0.0.1:{control_port}",
            *run_args,
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    controller.wait(timeout=30)
    summary = json.loads((out / "summary.json").read_text()) if run.returncode in (0, 1) else {}
    return run, summary


def _throw_junk(port: int, count: int) -> None:
    """Bytes that are not OSC, and OSC with the wrong address or arguments, at the control port once the run
    listens there (the port can no longer be bound)."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                break
        time.sleep(0.02)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        for k in range(count):
            if k % 3 == 0:
                data = b"\x00\x01 not osc at all"
            else:
                builder = OscMessageBuilder(address="/diffbot/wheels" if k % 3 == 1 else "/someone/else")
                builder.add_arg("fast")
                data = builder.build().dgram
            sender.sendto(data, ("127.0.0.1", port))
            time.sleep(0.01)


def _same(summary: dict) -> dict:
    """The summary less what the wall clock decides: timings, and the link's re-sent ticks."""
    same = timeless(summary)
    same["control"] = {k: v for k, v in summary["control"].items() if k not in ("resent", "address")}
    return same


@pytest.fixture(scope="module")
def paper_wire(tmp_path_factory):
    return wired_run("paper", tmp_path_factory.mktemp("wire") / "paper")


def test_the_example_controller_reaches_the_papers_goal_through_the_wire(paper_wire):
    run, summary = paper_wire
    assert run.returncode == 0, run.stderr
    assert summary["reached_goal"] and not summary["collision"] and summary["controller"] == "external"
    assert summary["final_error"]["position_m"] <= 0.01 and summary["final_error"]["heading_deg"] <= 2.0
    assert summary["control"]["pacing"] == "lockstep" and summary["control"]["malformed"] == 0


@pytest.mark.slow
def test_lockstep_runs_give_the_same_summary_twice(tmp_path):
    first, second = (wired_run("paper", tmp_path / "paper")[1] for _ in range(2))
    assert _same(first) == _same(second)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cluttered", "narrow_gap"])
def test_the_example_controller_reaches_two_more_goals(name, tmp_path):
    run, summary = wired_run(name, tmp_path / name)
    assert run.returncode == 0, run.stderr
    assert summary["reached_goal"] and summary["final_error"]["position_m"] <= 0.01


@pytest.mark.slow
def test_a_tenth_of_the_commands_lost_still_reaches_the_goal_and_malformed_ones_are_counted(tmp_path):
    """10 % of the controller's datagrams dropped on purpose, and junk thrown at the port: the lost commands
    are asked for again, the junk counted and dropped, and the run is the lossless one's."""
    run, summary = wired_run("paper", tmp_path / "lossy", "--drop", "0.1", "--seed", "3", junk=30)
    assert run.returncode == 0, run.stderr
    assert summary["reached_goal"]
    # Each datagram of junk counted once: malformed before the controller said hello, foreign after.
    assert summary["control"]["resent"] > 50 and summary["control"]["malformed"] + summary["control"]["foreign"] == 30


def test_a_silent_controller_ends_the_run_with_exit_1_saying_so(tmp_path):
    run = subprocess.run(
        [
            *DIFFBOT,
            "run",
            "paper",
            "--out",
            str(tmp_path / "out"),
            "--control",
            f"127.0.0.1:{free_port()}",
            "--control-timeout",
            "0.5",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 1
    last = run.stderr.strip().splitlines()[-1]
    assert "no controller said hello" in last and "Traceback" not in run.stderr
    assert not (tmp_path / "out" / "summary.json").exists()


def test_a_control_address_that_cannot_be_bound_is_exit_2(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        for address in (f"127.0.0.1:{port}", "127.0.0.1", "127.0.0.1:http"):
            run = subprocess.run(
                [*DIFFBOT, "run", "paper", "--out", str(tmp_path / "out"), "--control", address],
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert run.returncode == 2, address
            assert len(run.stderr.strip().splitlines()) == 1 and "--control" in run.stderr


def test_in_real_time_a_stale_command_stops_the_wheels():
    """The watchdog: the newest command applies until it is stale_s old, then the wheels get zero."""
    controller = ExternalController(f"127.0.0.1:{free_port()}", realtime=True, stale_s=0.1)
    controller.reset(None, None)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        builder = OscMessageBuilder(address="/diffbot/wheels")
        for value in (1, 4.0, 4.0, 0):
            builder.add_arg(value)
        sender.sendto(builder.build().dgram, ("127.0.0.1", controller.socket.getsockname()[1]))
        time.sleep(0.02)
        assert controller.step(None, 0.0) == (4.0, 4.0)  # the wheels' speeds as sent, rad/s
        time.sleep(0.15)
        assert controller.step(None, 0.01) == (0.0, 0.0) and controller.stats.stale_stops == 1
    controller.close()


@pytest.mark.slow
def test_in_real_time_the_example_controller_reaches_the_goal_at_the_wall_clocks_pace(tmp_path):
    """--realtime: commands applied as they arrive, the run paced at 1x (about 19 s of wall time)."""
    run, summary = wired_run("paper", tmp_path / "rt", run_args=("--realtime",))
    assert run.returncode == 0, run.stderr
    assert summary["reached_goal"] and summary["control"]["pacing"] == "realtime"
    assert 0.9 <= summary["real_time_factor"] <= 1.05


def _answer_then_fall_silent(port: int, answers: int, stop: threading.Event) -> None:
    """A controller that says hello, answers the first `answers` periods with the wheels still, then says nothing;
    at period 5 another process sends a hello and wheel commands of its own."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as link:
        link.bind(("127.0.0.1", 0))
        link.settimeout(0.05)
        while not stop.is_set():
            link.sendto(OscMessageBuilder(address="/diffbot/hello").build().dgram, ("127.0.0.1", port))
            try:
                data, peer = link.recvfrom(4096)
                break
            except TimeoutError:
                continue
        intruded = garbled = False
        while not stop.is_set():
            message = OscMessage(data)
            # Periods 1 to `answers`, each as often as it is asked for (a tick re-sent is the same period).
            if message.address == "/diffbot/tick" and message.params[0] == 5 and not intruded:
                # Someone else on the machine tries to take the run over, just before period 5's answer.
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
                    intruder.sendto(OscMessageBuilder(address="/diffbot/hello").build().dgram, ("127.0.0.1", port))
                    hijack = OscMessageBuilder(address="/diffbot/wheels")
                    for value in (5, 50.0, 50.0, 1):
                        hijack.add_arg(value)
                    intruder.sendto(hijack.build().dgram, ("127.0.0.1", port))
                intruded = True
            if message.address == "/diffbot/tick" and message.params[0] == 7 and not garbled:
                link.sendto(b"\x00 not osc", peer)  # the controller's own garbage: malformed, not foreign
                garbled = True
            if message.address == "/diffbot/tick" and message.params[0] <= answers:
                reply = OscMessageBuilder(address="/diffbot/wheels")
                # Period 3 asks the wheels for 500 rad/s, each its own way: past the motors, so scaled and counted.
                wheels = (500.0, -500.0) if message.params[0] == 3 else (0.0, 0.0)
                for value in (message.params[0], *wheels, 0):
                    reply.add_arg(value)
                link.sendto(reply.build().dgram, peer)
            try:
                data, peer = link.recvfrom(4096)
            except TimeoutError:
                continue


def test_a_controller_that_falls_silent_mid_run_leaves_the_summary_of_the_run_it_drove(tmp_path, capsys):
    """The loop ran, so the failed run's outputs are written: summary.json with its `control` and the reason. The
    controller that said hello first holds the run: another sender's datagrams are counted, said once, dropped."""
    port, stop = free_port(), threading.Event()
    peer = threading.Thread(target=_answer_then_fall_silent, args=(port, 20, stop), daemon=True)
    peer.start()
    try:
        code = main(
            [
                "run",
                "paper_ideal",
                "--out",
                str(tmp_path),
                "--quiet",
                "--record",
                "summary",
                "--control",
                f"127.0.0.1:{port}",
                "--control-timeout",
                "0.3",
            ]
        )
    finally:
        stop.set()
        peer.join(timeout=5)
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and "the controller went silent" in lines[-1] and "(the run ended at" in lines[-1], lines
    assert sum("not the controller" in line and "said hello first" in line for line in lines) == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "controller failed" and summary["control"]["commands"] == 20
    assert summary["control"]["foreign"] == 2  # the intruder's hello and command, dropped: the wheels stayed still
    assert summary["control"]["malformed"] == 1 and summary["control"]["clamped"] == 1
    assert summary["final_error"]["position_m"] == pytest.approx(math.dist((0.4, 0.4), (3.6, 2.6)), abs=0.002)
    assert (
        summary["sim_time_s"] >= 0.2 - 1e-9
        and summary["controller"] == "external"
        and "went silent" in summary["failure"]
    )
