"""Faults through the real CLI in a subprocess: signals, a held folder, unwritable and full outputs, stale outputs."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ring_toml
from test_recording import verify

DIFFBOT = [sys.executable, "-m", "sim.cli"]
SHORT_TOML = """name = "short"
[arena]
size = [4.0, 3.0]
[start]
x = 0.6
y = 1.0
theta_deg = 90.0
[goal]
x = 2.0
y = 1.4
theta_deg = -45.0
[[obstacles]]
x = 1.3
y = 1.2
radius = 0.15
"""
# A run long enough to be caught in the middle on a busy machine: at 0.05 m/s the short scenario's path lasts
# about 35 s of sim (5 s of wall time here).
SLOW_TOML = SHORT_TOML + "[controller]\ncruise_speed = 0.05\n[sim]\ntimeout_per_m_s = 40.0\n"
OUTPUTS = ("summary.json", "run.rrd", "plan.png")


@pytest.fixture
def short(tmp_path) -> Path:
    path = tmp_path / "short.toml"
    path.write_text(SHORT_TOML)
    return path


@pytest.fixture
def slow(tmp_path) -> Path:
    path = tmp_path / "slow.toml"
    path.write_text(SLOW_TOML)
    return path


def default_sigint() -> None:
    """In the child: Ctrl-C as a terminal delivers it, even when this suite was started in the background
    (a background shell job inherits SIGINT ignored, and Python then keeps ignoring it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_run(scenario: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*DIFFBOT, "run", str(scenario), "--out", str(out), "--quiet", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )


def wait_until_running(process: subprocess.Popen, out: Path, extra_s: float = 0.7) -> None:
    """Until the run holds its folder (the lock file is written after planning starts), and then a little."""
    deadline = time.monotonic() + 60
    while not (out / ".diffbot.lock").exists():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.02)
    time.sleep(extra_s)


def last_line(stderr: str) -> str:
    return stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("sig,code,word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")])
def test_a_signal_mid_run_closes_the_recording_and_claims_nothing(slow, tmp_path, sig, code, word):
    """SIGTERM ends like Ctrl-C: exit 143 / 130, one line, the recording closed and readable under a name that says
    it is partial, no summary, no stale or temporary files, the lock released."""
    out = tmp_path / "out"
    process = start_run(slow, out)
    wait_until_running(process, out)
    process.send_signal(sig)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == code, stderr
    assert word in last_line(stderr) and "Traceback" not in stderr
    assert sorted(p.name for p in out.iterdir()) == ["run.interrupted.rrd"]
    assert verify(out / "run.interrupted.rrd").returncode == 0


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_mid_run_stops_the_cameras_process_too(tmp_path, sig, code):
    """With latency the camera is captured in a process of its own (sim/loop/transport.py): the run still ends in one
    line with its recording closed, and that process does not outlive it."""
    from test_capture import capture_processes

    scenario = tmp_path / "latent.toml"
    scenario.write_text(SLOW_TOML + "[camera]\nlatency_s = 0.1\nexposure_s = 0.02\n")
    before = capture_processes()
    out = tmp_path / "out"
    process = start_run(scenario, out)
    wait_until_running(process, out)
    assert capture_processes() - before, "the run captures its frames in a process of its own"
    process.send_signal(sig)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == code and "Traceback" not in stderr, stderr
    assert verify(out / "run.interrupted.rrd").returncode == 0
    deadline = time.monotonic() + 10
    while capture_processes() - before and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not capture_processes() - before


def wait_until_importing(process: subprocess.Popen) -> None:
    """Until the CLI has its handlers and is loading the simulator: numpy's core is mapped into the process (nothing
    before the CLI's main imports numpy). A signal before then meets the interpreter's own start-up, not ours."""
    deadline = time.monotonic() + 60
    while b"_multiarray_umath" not in Path(f"/proc/{process.pid}/maps").read_bytes():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.002)


@pytest.mark.parametrize("delay", [0.0, 0.1, 0.3, 0.6])
def test_ctrl_c_during_start_up_prints_no_traceback(short, tmp_path, delay):
    """While the modules load too: an interrupt inside an extension's initialisation, or inside a dataclass's
    generated code (which CPython otherwise marks to end the process by SIGINT), is still "interrupted", 130.
    `delay` after the simulator starts loading lands in numpy's, MuJoCo's, OpenCV's or Rerun's initialisation."""
    out = tmp_path / "out"
    process = start_run(short, out)
    wait_until_importing(process)
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert "Traceback" not in stderr
    assert process.returncode in (0, 130)
    assert not (out / "summary.json").exists() or process.returncode == 0


def test_a_signal_once_the_outputs_are_whole_waits_for_the_clean_up(short, tmp_path, monkeypatch):
    """A Ctrl-C that comes while a finished run lets go of its renderers and its camera process is held back until
    they are closed (a GL context freed halfway fails again at the interpreter's exit), then delivered."""
    import sim.loop.simulation
    from sim import load_scenario, run

    closed, close = [], sim.loop.simulation.Simulation.close

    def interrupted_close(simulation):
        os.kill(os.getpid(), signal.SIGINT)
        close(simulation)
        closed.append(True)

    monkeypatch.setattr(sim.loop.simulation.Simulation, "close", interrupted_close)
    # Ctrl-C handled as Python handles it by default, even in a suite started as a background job (which inherits
    # SIGINT ignored: the run then rightly puts "ignored" back, and the held signal goes nowhere).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            run(load_scenario(str(short)), out=tmp_path / "out")
    finally:
        signal.signal(signal.SIGINT, previous)
    assert closed, "the clean-up was cut short"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(OUTPUTS)


def test_ctrl_c_as_a_finished_run_exits_prints_no_traceback(short, tmp_path):
    """Ctrl-C pressed again and again from the moment the summary is in place until the process is gone (its
    clean-up, then the interpreter's own teardown with MuJoCo's EGL display): the outputs stay whole and nothing
    but one line reaches stderr."""
    for trial in range(3):
        out = tmp_path / f"out{trial}"
        process = start_run(short, out)
        deadline = time.monotonic() + 60
        while not (out / "summary.json").exists() and process.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.001)
        time.sleep(0.01 * trial)
        while process.poll() is None:
            process.send_signal(signal.SIGINT)
            time.sleep(0.005)
        _, stderr = process.communicate(timeout=60)
        assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
        assert process.returncode in (0, 130, -signal.SIGINT), stderr
        assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)


def test_a_second_run_into_a_held_folder_is_refused_at_once(slow, short, tmp_path):
    """Exit 2 naming the folder and the holder's pid, within seconds; the first run finishes whole."""
    out = tmp_path / "out"
    first = start_run(slow, out)
    wait_until_running(first, out, extra_s=0.0)
    started = time.monotonic()
    second = subprocess.run([*DIFFBOT, "run", str(short), "--out", str(out), "--quiet"], capture_output=True, text=True)
    assert second.returncode == 2 and time.monotonic() - started < 20
    assert str(out) in last_line(second.stderr) and f"pid {first.pid}" in last_line(second.stderr)
    first.communicate(timeout=120)
    assert first.returncode == 0
    assert verify(out / "run.rrd").returncode == 0 and (out / "summary.json").exists()


def test_a_failed_run_removes_the_outputs_of_the_run_it_replaces(short, tmp_path):
    """An old run's three files, then a run with no path into the same folder: exit 1, and none of the old files."""
    out = tmp_path / "out"
    ok = subprocess.run([*DIFFBOT, "run", str(short), "--out", str(out), "--quiet"], capture_output=True, text=True)
    assert ok.returncode == 0 and all((out / name).exists() for name in OUTPUTS)
    enclosed = tmp_path / "enclosed.toml"
    enclosed.write_text(SHORT_TOML.split("[[obstacles]]")[0] + ring_toml(2.0, 1.4))
    failed = subprocess.run(
        [*DIFFBOT, "run", str(enclosed), "--out", str(out), "--quiet"], capture_output=True, text=True
    )
    assert failed.returncode == 1 and "no path" in last_line(failed.stderr)
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("name", OUTPUTS)
def test_an_output_blocked_by_a_directory_is_one_line_never_exit_0(short, tmp_path, name):
    out = tmp_path / "out"
    (out / name).mkdir(parents=True)
    result = subprocess.run([*DIFFBOT, "run", str(short), "--out", str(out), "--quiet"], capture_output=True, text=True)
    assert result.returncode in (1, 2) and "Traceback" not in result.stderr
    assert name in last_line(result.stderr) and "directory" in last_line(result.stderr)
    assert not (out / "summary.json").is_file()


def mounted_tmpfs(path: Path, options: str):
    """A tmpfs at path with these mount options, or skip where this machine does not allow mounting."""
    path.mkdir(parents=True, exist_ok=True)
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    return path


@pytest.fixture
def tmpfs(tmp_path):
    mounted = []

    def make(options: str) -> Path:
        mounted.append(mounted_tmpfs(tmp_path / f"mnt{len(mounted)}", options))
        return mounted[-1]

    yield make
    for path in mounted:
        subprocess.run(["umount", str(path)], capture_output=True)


def test_a_full_disk_is_exit_1_with_one_line_and_no_summary(short, tmpfs):
    """A 1 MiB file system: the recording (about 2 MB) cannot be written, and the run says so."""
    out = tmpfs("size=1m")
    result = subprocess.run(
        [*DIFFBOT, "run", str(short), "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "No space left on device" in last_line(result.stderr)
    assert not [p for p in out.iterdir() if not p.name.startswith(".diffbot")]


def test_a_read_only_folder_is_refused_before_the_run(short, tmpfs):
    out = tmpfs("ro,size=1m")
    result = subprocess.run([*DIFFBOT, "run", str(short), "--out", str(out), "--quiet"], capture_output=True, text=True)
    assert result.returncode == 2 and "Read-only file system" in last_line(result.stderr)
    assert os.listdir(out) == []
