"""The command line as users meet it: bad input, exit codes, one-line errors, determinism."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ring_toml, short_scenario, timeless

from sim.cli import plan_json
from sim.loop.experiment import run
from sim.loop.planning import plan_scenario
from sim.scenario.parse import load_scenario

DIFFBOT = [sys.executable, "-m", "sim.cli"]
VALID = """name = "t"
[arena]
size = [4.0, 3.0]
[start]
x = 0.5
y = 0.5
theta_deg = 0.0
[goal]
x = 3.5
y = 2.5
theta_deg = 90.0
"""
ENCLOSED = VALID + ring_toml(3.5, 2.5)

# (id, file text or None for a missing file, expected exit code, text the last stderr line must contain)
BAD = [
    ("malformed_toml", "name = 't'\n[arena\nsize = [4, 3]\n", 2, "not valid TOML"),
    ("empty_file", "", 2, "name: is required"),
    ("missing_table", VALID.replace("[goal]\nx = 3.5\ny = 2.5\ntheta_deg = 90.0\n", ""), 2, "goal: is required"),
    ("angle_as_string", VALID.replace("theta_deg = 90.0", 'theta_deg = "90"'), 2, "goal.theta_deg"),
    ("nan", VALID.replace("x = 3.5", "x = nan"), 2, "goal.x: must be finite"),
    ("zero_size", VALID.replace("[4.0, 3.0]", "[0.0, 3.0]"), 2, "arena.size[0]: must lie in"),
    ("negative_radius", VALID + "[[obstacles]]\nx = 2.0\ny = 1.5\nradius = -0.2\n", 2, "obstacles[0].radius"),
    ("zero_radius", VALID + "[[obstacles]]\nx = 2.0\ny = 1.5\nradius = 0\n", 2, "obstacles[0].radius"),
    ("arena_wrong_length", VALID.replace("[4.0, 3.0]", "[4.0]"), 2, "arena.size"),
    ("unknown_key_typo", VALID + "[[obstacle]]\nx = 2.0\ny = 1.5\nradius = 0.2\n", 2, "obstacle: unknown key"),
    ("start_outside", VALID.replace("x = 0.5", "x = -1.0"), 2, "start:"),
    ("goal_near_obstacle", VALID + "[[obstacles]]\nx = 3.5\ny = 2.2\nradius = 0.2\n", 2, "goal: is"),
    ("missing_file", None, 2, "cannot read scenario file"),
    ("not_utf8", "name = '\udcff'\n", 2, "not UTF-8"),
    ("unreachable_goal", ENCLOSED, 1, "no path"),
]


def diffbot(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*DIFFBOT, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def bad_input_args(tmp_path: Path, command: str, text: str | None) -> tuple[list[str], Path]:
    """The command's arguments for a scenario file holding `text` (None: no file), and its --out."""
    scenario = tmp_path / "scenario.toml"
    if text is not None:
        scenario.write_bytes(text.encode("utf-8", errors="surrogateescape"))
    out = tmp_path / "out"
    return [command, str(scenario)] + (["--out", str(out), "--quiet"] if command == "run" else []), out


@pytest.mark.parametrize("text,code,message", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
@pytest.mark.parametrize("command", ["plan", "run"])
def test_bad_input_gets_its_exit_code_and_a_one_line_error(cli, tmp_path, command, text, code, message):
    """Documented exit code, the last stderr line names the problem, no traceback, no summary claiming success
    (the command line in this process; the next test runs it as the console does)."""
    args, out = bad_input_args(tmp_path, command, text)
    returncode, stdout, stderr = cli(*args)
    assert returncode == code, stderr
    assert message in stderr.strip().splitlines()[-1]
    assert "Traceback" not in stderr
    assert stdout.strip() == ""
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize("case", ["malformed_toml", "goal_near_obstacle", "unreachable_goal"])
@pytest.mark.parametrize("command", ["plan", "run"])
def test_bad_input_through_a_process_of_its_own_is_the_same_line(tmp_path, command, case):
    """Through `python -m sim.cli`, as a user meets it: the same exit code and line, nothing else on stderr."""
    _, text, code, message = next(b for b in BAD if b[0] == case)
    args, out = bad_input_args(tmp_path, command, text)
    result = diffbot(*args, cwd=tmp_path)
    assert result.returncode == code, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr
    assert result.stdout.strip() == "" and not (out / "summary.json").exists()


def test_output_directory_that_cannot_be_made_is_exit_2(tmp_path):
    (tmp_path / "taken").write_text("a file, not a directory")
    result = diffbot("run", "open", "--out", str(tmp_path / "taken"), "--quiet", cwd=tmp_path)
    assert result.returncode == 2 and "--out" in result.stderr.strip().splitlines()[-1]
    assert "Traceback" not in result.stderr


def test_camera_too_coarse_for_the_tag_is_bad_input(tmp_path):
    """A 12 x 9 m arena at 640 x 480 leaves the tag's cells under a pixel: refused before anything is written."""
    scenario = tmp_path / "big.toml"
    scenario.write_text(VALID.replace("[4.0, 3.0]", "[12.0, 9.0]"))
    result = diffbot("run", str(scenario), "--out", str(tmp_path / "out"), "--quiet", cwd=tmp_path)
    assert result.returncode == 2 and "camera:" in result.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "out" / "summary.json").exists() and not (tmp_path / "out" / "run.rrd").exists()


def test_a_lens_too_blurred_for_the_tag_is_bad_input_naming_the_keys(cli, tmp_path):
    """Defocus 2 px at 640 x 480 leaves the tag's 2.7 px cells 7 % of their contrast, where no decoder reads them:
    refused before anything is written, by plan as by run; 1.5 px (57 % of frames decoded) is not refused."""
    from sim.scenario.validate import MIN_CELL_CONTRAST, cell_contrast, max_defocus_px

    assert cell_contrast(2.7, 2.0) == pytest.approx(0.067, abs=0.001) and cell_contrast(2.7, 0.0) == 1.0
    assert cell_contrast(2.7, max_defocus_px(2.7)) == pytest.approx(MIN_CELL_CONTRAST)
    assert 1.5 < max_defocus_px(2.7) < 1.75  # between the defocus decoded in 57 % of frames and in 2.5 %
    scenario = tmp_path / "blurred.toml"
    for defocus, refused in ((2.0, True), (1.5, False)):
        scenario.write_text(VALID + f"[camera]\ndefocus_px = {defocus}\n")
        code, _, stderr = cli("plan", str(scenario))
        last = stderr.strip().splitlines()[-1] if stderr.strip() else ""
        assert (code == 2) == refused, stderr
        if refused:
            assert "camera: a defocus of 2 px keeps 7 % of the contrast" in last and "camera.defocus_px" in last
    scenario.write_text(VALID + "[camera]\ndefocus_px = 2.0\n")
    code, _, stderr = cli("run", str(scenario), "--out", str(tmp_path / "out"), "--quiet")
    assert code == 2 and "camera.defocus_px" in stderr and not (tmp_path / "out" / "summary.json").exists()


def test_imperfections_each_within_its_limit_are_judged_together(cli, tmp_path):
    """Defocus 1.66 px (its own limit 1.67) with read noise 16, JPEG 20 and vignetting 0.6 decoded none of 40 poses:
    refused, one line naming every key; defocus 1.0 px under the same noise decoded 39 of 40 and is not. Alone, the
    noise keeps no blur-free camera from decoding: noise 64 with JPEG 10, which decoded 30 of 40, passes."""
    from sim.scenario.validate import MIN_CELL_CONTRAST, needed_contrast

    assert needed_contrast(0.0, 0, 0.0, 480, 640) == MIN_CELL_CONTRAST  # each blur's own limit is the budget's
    assert needed_contrast(64.0, 10, 0.9, 480, 640) > needed_contrast(16.0, 20, 0.6, 480, 640) > MIN_CELL_CONTRAST
    scenario = tmp_path / "together.toml"
    noisy = "noise_std = 16.0\nstream_jpeg_quality = 20\nvignetting = 0.6\n"
    for camera, refused in (
        (f"defocus_px = 1.66\n{noisy}", True),
        (f"defocus_px = 1.0\n{noisy}", False),
        ("noise_std = 64.0\nstream_jpeg_quality = 10\n", False),
    ):
        scenario.write_text(VALID + f"[camera]\n{camera}")
        code, _, stderr = cli("plan", str(scenario))
        assert (code == 2) == refused, stderr
        if refused:
            last = stderr.strip().splitlines()[-1]
            assert "camera: together the imperfections leave the tag's 2.70 px cells 15 %" in last
            for key in ("camera.defocus_px", "camera.noise_std", "camera.stream_jpeg_quality", "camera.vignetting"):
                assert key in last


def test_an_exposure_that_smears_the_tags_cells_is_bad_input_naming_the_keys(cli, tmp_path):
    """At cruise (0.35 m/s) an 80 ms exposure smears the 2.7 px cells over 4.5 px, keeping 19 % of their contrast:
    no frame of 40 decoded; 70 ms (34 %) decoded 98 %, and is not refused."""
    from sim.scenario.validate import MIN_MOTION_CONTRAST, max_exposure_s, motion_contrast

    assert motion_contrast(2.7, 0.0) == 1.0 and motion_contrast(2.7, 5.4) == pytest.approx(0.0, abs=1e-12)
    assert motion_contrast(2.7, 4.5) == pytest.approx(0.19, abs=0.01)
    assert motion_contrast(2.7, 0.35 * max_exposure_s(2.7, 0.35)) == pytest.approx(MIN_MOTION_CONTRAST, abs=1e-6)
    scenario = tmp_path / "smeared.toml"
    for exposure, refused in ((0.09, True), (0.07, False)):
        scenario.write_text(VALID + f"[camera]\nexposure_s = {exposure}\n")
        code, _, stderr = cli("plan", str(scenario))
        assert (code == 2) == refused, stderr
        if refused:
            last = stderr.strip().splitlines()[-1]
            assert (
                f"camera: an exposure of {exposure:g} s blurs the tag" in last and "camera.exposure_s at most" in last
            )
            assert "controller.cruise_speed" in last


@pytest.mark.parametrize("seed", ["many", "-1", "1.5"])
def test_bad_seed_is_exit_2(tmp_path, seed):
    result = diffbot("plan", "paper", "--seed", seed, cwd=tmp_path)
    assert result.returncode == 2 and "--seed" in result.stderr.strip().splitlines()[-1]
    assert "Traceback" not in result.stderr


def test_plan_prints_the_contract_json(tmp_path):
    result = diffbot("plan", "paper", "--seed", "3", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    plan = json.loads(result.stdout)
    # The contract's keys, and the start and goal poses an external controller needs.
    assert plan["goal"] == {"x": 3.6, "y": 2.6, "theta_deg": 90.0}
    assert set(plan) == {
        "start",
        "goal",
        "scenario",
        "seed",
        "length_m",
        "inflation_m",
        "plan_time_s",
        "iterations",
        "evaluations",
        "cost_history",
        "path",
    }
    assert plan["scenario"] == "paper" and plan["seed"] == 3
    assert plan["path"][0] == [0.4, 0.4] and plan["path"][-1] == [3.6, 2.6]


def test_same_seed_same_plan_json():
    scenario = load_scenario("cluttered")
    first, second = (plan_json(scenario, 4, plan_scenario(scenario, 4)) for _ in range(2))
    assert timeless(first) == timeless(second)
    assert timeless(first) != timeless(plan_json(scenario, 5, plan_scenario(scenario, 5)))


def test_same_seed_same_summary(short_run, tmp_path):
    """A second run of the same scenario and seed gives the same summary.json, number for number, timings aside."""
    _, first = short_run
    second = run(short_scenario(), seed=1, out=tmp_path).summary
    assert timeless(first) == timeless(second)


def test_plan_refuses_the_camera_that_run_refuses(tmp_path):
    """plan and run agree on what is valid: the too-coarse camera is bad input for both."""
    scenario = tmp_path / "big.toml"
    scenario.write_text(VALID.replace("[4.0, 3.0]", "[12.0, 9.0]"))
    result = diffbot("plan", str(scenario), cwd=tmp_path)
    assert result.returncode == 2 and "camera:" in result.stderr.strip().splitlines()[-1]
    assert result.stdout == ""


def test_a_failed_run_says_why_and_writes_a_whole_strict_summary(tmp_path):
    """A controller that quits at the start: exit 1, a line saying it stopped off the goal, all three outputs,
    and null (never NaN) where nothing could be measured."""
    (tmp_path / "quit.py").write_text(
        "class Quitter:\n    done = True\n    def reset(self, path, goal):\n        pass\n"
        "    def step(self, estimate, t):\n        return 0.0, 0.0\n"
    )
    scenario = tmp_path / "quit.toml"
    scenario.write_text(VALID + '[controller]\nkind = "quit:Quitter"\n')
    out = tmp_path / "out"
    result = diffbot("run", str(scenario), "--out", str(out), "--quiet", cwd=tmp_path)
    assert result.returncode == 1
    assert "stopped" in result.stderr.strip().splitlines()[-1] and "outside the tolerance" in result.stderr
    text = (out / "summary.json").read_text()
    summary = json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in summary.json"))
    assert summary["status"] == "off goal" and summary["tracking"]["cross_track_rms_m"] is None
    assert (out / "run.rrd").exists() and (out / "plan.png").exists()


def test_a_simulator_that_cannot_load_is_one_line_and_exit_1(tmp_path):
    """An unknown MUJOCO_GL makes MuJoCo refuse to import: one line naming it, exit 1, nothing written."""
    import os

    result = subprocess.run(
        [*DIFFBOT, "run", "paper", "--out", str(tmp_path / "out"), "--quiet"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
        env={**os.environ, "MUJOCO_GL": "no_such_backend"},
    )
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "cannot load the simulator" in result.stderr and "MUJOCO_GL" in result.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "out").exists()


def test_an_option_a_command_does_not_take_is_named_once(capsys):
    """`diffbot plan --set`: the line names the option, and says "diffbot:" once."""
    from sim.cli import main

    assert main(["plan", "paper", "--set", "camera.fps=60"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == ["diffbot: unrecognized arguments: --set camera.fps=60"]


def test_a_bad_tuio_option_is_named_as_the_option(capsys):
    from sim.cli import main

    assert main(["run", "paper", "--tuio", "nonsense", "--out", "unused"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("diffbot: --tuio 'nonsense': must be HOST:PORT") and ".toml" not in line


def test_our_signal_raised_in_a_finaliser_is_not_reported_but_other_errors_are():
    """A Ctrl-C whose handler raises inside a finaliser or an import's weakref callback is noted and ends the run
    where it can; Python's "Exception ignored in ..." report of it is dropped, anything else's is kept."""
    from types import SimpleNamespace

    from sim.cli import Interrupted, Terminated, _signal_unraisable

    reported = []
    hook = _signal_unraisable(reported.append)
    for error in (Interrupted(), Terminated()):
        hook(SimpleNamespace(exc_value=error))
    assert reported == []
    other = SimpleNamespace(exc_value=ValueError("a finaliser's own fault"))
    hook(other)
    assert reported == [other]
