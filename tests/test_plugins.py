"""A user's plug-in that misbehaves is blamed by name, through the real CLI: never an internal error, and a run whose
loop ran writes the outputs a failed run writes."""

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import sim
from sim.cli import main

PLUGINS = textwrap.dedent(
    """
    import numpy as np

    class Straight:
        def plan(self, problem, rng):
            return np.array([problem.start[:2], problem.goal[:2]])

    class Raises:
        def plan(self, problem, rng):
            raise ValueError("no idea")

    class Exits:
        def plan(self, problem, rng):
            raise SystemExit(0)

    class Nothing:
        def plan(self, problem, rng):
            return None

    class TooFew:
        def plan(self, problem):
            return None

    class Drives:
        done = False

        def reset(self, path, goal):
            self.done = False

        def step(self, estimate, t):
            return self.answer()

    class StepRaises(Drives):
        def answer(self):
            raise RuntimeError("lost")

    class StepExits(Drives):
        def answer(self):
            raise SystemExit(0)

    class ReturnsNone(Drives):
        def answer(self):
            return None

    class ReturnsText(Drives):
        def answer(self):
            return "fast"

    class ReturnsThree(Drives):
        def answer(self):
            return 0.1, 0.0, 0.0

    class ReturnsNan(Drives):
        def answer(self):
            return float("nan"), 0.0

    class ReturnsHuge(Drives):
        def answer(self):
            return 1e308, 0.0

    class NoDone:
        def reset(self, path, goal):
            pass

        def step(self, estimate, t):
            return 0.0, 0.0

    class StepArity(Drives):
        def step(self, estimate):
            return 0.0, 0.0
    """
)
SCENARIO = (
    'name = "plugins"\n[arena]\nsize = [4.0, 3.0]\n[start]\nx = 0.6\ny = 1.0\ntheta_deg = 0.0\n'
    '[goal]\nx = 2.0\ny = 1.4\ntheta_deg = 0.0\n[planner]\nkind = "{planner}"\n[controller]\nkind = "{controller}"\n'
)


def run_cli(tmp_path, capsys, planner: str = "mine:Straight", controller: str = "samson") -> tuple[int, str, dict]:
    """`diffbot run` of a scenario beside mine.py: (exit code, last stderr line, the files in --out)."""
    (tmp_path / "mine.py").write_text(PLUGINS)
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.format(planner=planner, controller=controller))
    out = tmp_path / "out"
    code = main(["run", str(scenario), "--out", str(out), "--quiet"])
    lines = capsys.readouterr().err.strip().splitlines()
    return code, lines[-1] if lines else "", {p.name: p for p in out.iterdir()} if out.exists() else {}


@pytest.mark.parametrize(
    ("kind", "what"),
    [
        ("mine:StepRaises", "raised RuntimeError: lost"),
        ("mine:StepExits", "raised SystemExit: 0"),
        ("mine:ReturnsNone", "returned None, not two numbers"),
        ("mine:ReturnsText", "returned 'fast', not two numbers"),
        ("mine:ReturnsThree", "returned (0.1, 0.0, 0.0), not two numbers"),
        ("mine:ReturnsNan", "not finite"),
        ("mine:ReturnsHuge", "no wheel speed"),
    ],
)
def test_a_controller_that_fails_mid_run_is_exit_1_naming_it_with_a_failed_runs_outputs(tmp_path, capsys, kind, what):
    code, line, files = run_cli(tmp_path, capsys, controller=kind)
    assert code == 1 and line.startswith(f"diffbot: controller {kind!r} ") and what in line, line
    assert "internal error" not in line
    assert {"run.rrd", "summary.json"} <= set(files) and not [name for name in files if name.startswith(".")]
    summary = json.loads(files["summary.json"].read_text())
    assert summary["status"] == "controller failed" and what in summary["failure"] and not summary["reached_goal"]
    assert summary["controller"] == kind and math.isclose(summary["sim_time_s"], 0.0, abs_tol=0.02)


@pytest.mark.parametrize(
    ("kind", "what"),
    [
        ("mine:NoDone", "it has no `done` after reset()"),
        ("mine:StepArity", "step() must take (estimate, t)"),
    ],
)
def test_a_controller_that_breaks_the_protocol_is_refused_by_name(tmp_path, capsys, kind, what):
    code, line, files = run_cli(tmp_path, capsys, controller=kind)
    assert code in (1, 2) and kind in line and what in line and "internal error" not in line, line
    assert "summary.json" not in files


@pytest.mark.parametrize(
    ("kind", "code", "what"),
    [
        ("mine:Raises", 1, "planner 'mine:Raises' raised ValueError: no idea"),
        ("mine:Exits", 1, "planner 'mine:Exits' raised SystemExit: 0"),
        ("mine:Nothing", 1, "planner 'mine:Nothing': its path"),
        ("mine:TooFew", 2, "'mine:TooFew' is not a planner: plan() must take (problem, rng)"),
    ],
)
def test_a_planner_that_fails_is_blamed_by_name_and_nothing_claims_success(tmp_path, capsys, kind, code, what):
    exit_code, line, files = run_cli(tmp_path, capsys, planner=kind)
    assert exit_code == code and what in line and "internal error" not in line, line
    assert "summary.json" not in files


def test_the_diffbot_command_finds_a_plug_in_in_the_current_folder(tmp_path):
    """`diffbot plan` (the installed console script, not `python -m`) run where mine.py is, with a scenario elsewhere
    naming mine:Straight, plans with it: the current folder is on the import path as under `python -m`."""
    (tmp_path / "mine.py").write_text(PLUGINS)
    elsewhere = tmp_path / "scenarios"
    elsewhere.mkdir()
    scenario = elsewhere / "plug.toml"
    scenario.write_text(SCENARIO.format(planner="mine:Straight", controller="samson"))
    diffbot = Path(sys.executable).parent / "diffbot"
    done = subprocess.run([str(diffbot), "plan", str(scenario)], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert len(json.loads(done.stdout)["path"]) > 2  # the straight line, densified


def test_a_fleet_given_one_robots_plug_in_is_bad_input():
    """sim.run(fleet, controller=obj) is refused as sim.BadInput (exit 2 from the CLI), naming the keys to use."""
    with pytest.raises(sim.BadInput, match="robot's own"):
        sim.run(sim.load_scenario("paper_three"), controller=object())
