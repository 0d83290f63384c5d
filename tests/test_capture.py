"""The camera's capture in a process of its own beside the physics (sim/loop/transport.py): the same numbers as inline,
and a process that never outlives its run, whatever ends it."""

import os
import signal
from pathlib import Path

import pytest
from conftest import SHORT, scenario_dict, short_scenario, timeless

from sim.loop.experiment import run
from sim.loop.simulation import Simulation
from sim.scenario.parse import parse_scenario

# A camera with latency (so frames are captured in a process) and the chain's other imperfections.
CHAIN = {
    "latency_s": 0.06,
    "exposure_s": 0.02,
    "dropout": 0.1,
    "dropout_burst_frames": 2.0,
    "defocus_px": 0.6,
    "vignetting": 0.3,
    "stream_jpeg_quality": 80,
    "noise_std": 3.0,
}


def capture_processes() -> set[int]:
    """The pids of the capture processes (`sim.loop.transport.serve`) this test process started, or its runs did:
    those that descend from it (another test session's, on the same machine, are not this one's)."""
    parents, serving = {}, set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
                if b"sim.loop.transport.serve()" in (entry / "cmdline").read_bytes():
                    serving.add(int(entry.name))
            except (OSError, ValueError, IndexError):
                pass
    me = os.getpid()

    def descends(pid: int) -> bool:
        while pid > 1:
            pid = parents.get(pid, 0)
            if pid == me:
                return True
        return False

    return {pid for pid in serving if descends(pid)}


def test_a_run_captured_in_a_process_gives_the_numbers_of_one_captured_inline(monkeypatch):
    scenario = short_scenario(camera=CHAIN)
    simulation = Simulation(scenario)
    assert type(simulation.capture).__name__ == "ProcessCapture"
    simulation.close()
    beside = run(scenario, seed=3).summary
    monkeypatch.setenv("DIFFBOT_CAPTURE", "inline")
    inline = run(scenario, seed=3).summary
    assert beside["reached_goal"] and beside["pose_estimate"]["detected"] > 0
    assert timeless(beside) == timeless(inline)


def test_a_run_without_a_recording_gives_the_numbers_of_one_recorded(tmp_path):
    """Frames the recording would take whole are not rendered without one, but their read noise is still drawn:
    the noisy frames after them, and so every number, are the same either way."""
    scenario = parse_scenario(scenario_dict(**SHORT, camera={**CHAIN, "record_fps": 10.0}), "short.toml")
    recorded = run(scenario, seed=2, out=tmp_path / "recorded").summary
    unrecorded = run(scenario, seed=2, out=tmp_path / "summary", record="summary").summary
    assert recorded["pose_estimate"]["detected"] > 0 and recorded["rrd"] and not unrecorded["rrd"]
    recorded.pop("rrd"), unrecorded.pop("rrd")
    assert timeless(recorded) == timeless(unrecorded)


def test_the_capture_process_ends_with_its_run():
    before = capture_processes()
    scenario = short_scenario(camera=CHAIN)
    simulation = Simulation(scenario)
    (pid,) = capture_processes() - before
    simulation.reset(0)
    for _ in range(20):
        simulation.step()
    simulation.close()
    assert simulation.capture.process.returncode == 0 and pid not in capture_processes()


def test_a_capture_process_that_dies_fails_the_run_in_one_line():
    """A crash on the camera's side is the loop's error, said once, not a hang."""
    scenario = short_scenario(camera=CHAIN)
    simulation = Simulation(scenario)
    try:
        simulation.reset(0)
        for _ in range(10):
            simulation.step()
        os.kill(simulation.capture.process.pid, signal.SIGKILL)
        with pytest.raises(RuntimeError, match="camera's process"):
            for _ in range(200):
                simulation.step()
        with pytest.raises(RuntimeError, match="camera's process"):  # and again, never a wait for ever
            simulation.result()
    finally:
        simulation.close()


def test_a_simulation_dropped_without_close_does_not_leave_its_capture_process_running():
    import gc
    import time

    before = capture_processes()
    simulation = Simulation(short_scenario(camera=CHAIN))
    simulation.reset(0)
    (pid,) = capture_processes() - before
    del simulation
    gc.collect()
    deadline = time.monotonic() + 10
    while pid in capture_processes() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert pid not in capture_processes()


def test_the_capture_process_finds_modules_as_its_caller_does(tmp_path):
    """A script whose folder shadows a standard module (re.py) runs, as its own interpreter does: the process gets
    the caller's sys.path in the caller's order, not ahead of the standard library."""
    import subprocess
    import sys

    (tmp_path / "re.py").write_text("raise ImportError('the standard library was shadowed')\n")
    script = tmp_path / "latent.py"
    script.write_text(
        "import sim\n"
        "from sim.scenario.parse import parse_scenario\n"
        f"scenario = parse_scenario({scenario_dict(**SHORT, camera=CHAIN)!r}, 'short.toml')\n"
        "print(sim.run(scenario, seed=0).summary['reached_goal'])\n"
    )
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "True", result.stderr[-2000:]
