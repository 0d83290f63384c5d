"""Fuzzing the CLI with mutated scenarios: never a traceback, a hang, an unknown exit code, a silent failure,
or a file left behind by a refused input."""

import contextlib
import io
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fuzz import cases
from test_faults import SHORT_TOML

from sim.cli import main

DIFFBOT = [sys.executable, "-m", "sim.cli"]
CASE_LIMIT_S = 60


def check(command: str, scenario: str, out: Path) -> str | None:
    """None if the CLI handled the case as the contract says, else what went wrong."""
    args = [*DIFFBOT, command, scenario] + (["--out", str(out), "--quiet"] if command == "run" else [])
    try:
        result = subprocess.run(args, capture_output=True, text=True, timeout=CASE_LIMIT_S, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return f"hung past {CASE_LIMIT_S} s"
    wrong = verdict(result.returncode, result.stderr)
    if wrong is not None:
        return wrong
    if command == "run" and result.returncode == 2 and out.exists() and any(out.iterdir()):
        return f"exit 2 left {sorted(p.name for p in out.iterdir())} in --out"
    return None


def verdict(code: int, stderr: str) -> str | None:
    """None if an exit code and its stderr are as the contract says, else what is wrong."""
    stderr = stderr.strip()
    if "Traceback" in stderr or "internal error" in stderr:
        return f"exit {code}: {stderr[-600:]}"
    if code not in (0, 1, 2):
        return f"exit code {code}: {stderr[-300:]}"
    last = stderr.splitlines()[-1] if stderr else ""
    if code and not last.startswith("diffbot: "):
        return f"exit {code} without a line saying why"
    return None


def check_in_process(command: str, scenario: str) -> str | None:
    """check() through sim.cli.main in this process: `plan` writes nothing, so a process of its own adds nothing."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main([command, scenario])
    return verdict(code, stderr.getvalue())


def fuzz(command: str, count: int, folder: Path, seed: int) -> dict[str, str]:
    paths = cases(count, folder / "cases", seed)
    outs = [folder / "out" / str(i) for i in range(len(paths))]
    with ThreadPoolExecutor(max_workers=2) as pool:
        verdicts = list(pool.map(lambda args: check(command, *args), zip(paths, outs)))
    return {path: verdict for path, verdict in zip(paths, verdicts) if verdict is not None}


def test_fuzzed_scenarios_sample_through_plan_and_run(tmp_path):
    """A sample for every test run: 40 cases through `plan` (in this process), 4 through `run` (each in its own)."""
    paths = cases(40, tmp_path / "plan", seed=1)
    assert {path: wrong for path in paths if (wrong := check_in_process("plan", path)) is not None} == {}
    assert fuzz("run", 4, tmp_path / "run", seed=2) == {}


def test_the_in_process_check_can_fail(tmp_path):
    """A case the CLI refuses is passed as refused; a traceback would not be."""
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n')
    assert check_in_process("plan", str(bad)) is None
    assert verdict(1, "Traceback (most recent call last):\n  ...") is not None
    assert verdict(2, "") is not None and verdict(0, "") is None


@pytest.mark.slow
def test_fuzzed_scenarios_through_plan(tmp_path):
    """300 mutated scenarios and every odd file kind through `plan` (`pytest -m slow`)."""
    assert fuzz("plan", 300, tmp_path, seed=10) == {}


@pytest.mark.slow
def test_fuzzed_scenarios_through_run(tmp_path):
    """40 mutated scenarios and every odd file kind through `run` (`pytest -m slow`)."""
    assert fuzz("run", 40, tmp_path, seed=20) == {}


SWEEP_KEYS = [
    "camera.fps",
    "camera.latency_s",
    "planner.pso.particles",
    "controller.kind",
    "estimator.kind",
    "nosuch.key",
    "camera",
    "goal.x",
    "a..b",
]
SWEEP_VALUES = ["30", "0.1", "1e308", "nan", '"fused"', '"mine:X"', "true", "[1, 2]", "x", "", "-1", "1" + "0" * 30]
SWEEP_SEEDS = ["0", "0-1", "3-1", "x", str(2**63), "0-20000", "-1"]


def sweep_cases(count: int, folder: Path, seed: int) -> list[list[str]]:
    """`diffbot sweep` argument lists with random --seeds and --set options over a short scenario, each run held to
    one second (so valid ones end quickly, as ok, failed or error rows)."""
    rng = np.random.default_rng(seed)
    scenario = folder / "s.toml"
    scenario.write_text(SHORT_TOML)
    out = []
    for i in range(count):
        values = ",".join(SWEEP_VALUES[int(v)] for v in rng.integers(len(SWEEP_VALUES), size=int(rng.integers(1, 3))))
        args = [
            str(scenario),
            "--seeds",
            SWEEP_SEEDS[int(rng.integers(len(SWEEP_SEEDS)))],
            "--time-limit",
            "1",
            "--out",
            str(folder / f"out{i}"),
        ]
        if rng.random() < 0.8:
            args += ["--set", f"{SWEEP_KEYS[int(rng.integers(len(SWEEP_KEYS)))]}={values}"]
        out.append(args)
    return out


@pytest.mark.slow
def test_fuzzed_sweeps(tmp_path):
    """30 sweeps of random seeds and --set options (`pytest -m slow`): exit 0, 1 or 2 with a line, never a traceback."""
    wrong = {}
    for args in sweep_cases(30, tmp_path, seed=30):
        result = subprocess.run([*DIFFBOT, "sweep", *args], capture_output=True, text=True, timeout=300)
        verdict_of = verdict(result.returncode, result.stderr)
        if verdict_of is not None:
            wrong[" ".join(args)] = verdict_of
    assert wrong == {}
