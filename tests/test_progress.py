"""The progress line of sweep, suite and bench: on a terminal redrawn in place (done of total, failures, the time
left), anywhere else one line when the command ends and nothing before."""

import io
import subprocess
import sys

from test_faults import SHORT_TOML

from sim.experiments.progress import ProgressLine


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_line_is_redrawn_in_place_and_ends_with_the_total():
    stream = Terminal()
    report = ProgressLine("sweep", 3, stream=stream)
    report.tick(note="a")
    report.tick(failed=True, note="b")
    report.tick(note="c")
    report.close()
    text = stream.getvalue()
    frames = text.split("\r\033[K")[1:]
    assert frames[0] == "sweep: 0/3 runs done, 0 failed"
    assert frames[1].startswith("sweep: 1/3 runs done, 0 failed, about ") and frames[1].endswith(" left (a)")
    assert frames[2].startswith("sweep: 2/3 runs done, 1 failed, about ")
    assert frames[-1].startswith("sweep: 3/3 runs done, 1 failed in ") and text.endswith(" s\n")
    assert text.count("\n") == 1


def test_off_a_terminal_only_the_final_line_is_written():
    stream = io.StringIO()
    report = ProgressLine("suite", 2, done=0, stream=stream)
    report.tick()
    assert stream.getvalue() == ""
    report.tick(failed=True)
    report.close()
    report.close()
    assert stream.getvalue().startswith("suite: 2/2 runs done, 1 failed in ") and stream.getvalue().count("\n") == 1


def test_a_sweep_into_a_file_writes_one_progress_line_at_its_end(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT_TOML)
    out = tmp_path / "sweep"
    command = [sys.executable, "-m", "sim.cli", "sweep", str(scenario), "--seeds", "0-1", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert [line for line in lines if line.startswith("sweep:")] == lines[-1:]
    assert lines[-1].startswith("sweep: 2/2 runs done, 0 failed in ") and "\r" not in done.stderr
