"""Fuzzing the CLI with mutated scenarios: never a traceback, a hang, an unknown exit code, a silent failure,
or a file left behind by a refused input."""

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fuzz import cases

DIFFBOT = [sys.executable, "-m", "sim.cli"]
CASE_LIMIT_S = 60


def check(command: str, scenario: str, out: Path) -> str | None:
    """None if the CLI handled the case as the contract says, else what went wrong."""
    args = [*DIFFBOT, command, scenario] + (["--out", str(out), "--quiet"] if command == "run" else [])
    try:
        result = subprocess.run(args, capture_output=True, text=True, timeout=CASE_LIMIT_S, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return f"hung past {CASE_LIMIT_S} s"
    stderr = result.stderr.strip()
    if "Traceback" in stderr or "internal error" in stderr:
        return f"exit {result.returncode}: {stderr[-600:]}"
    if result.returncode not in (0, 1, 2):
        return f"exit code {result.returncode}: {stderr[-300:]}"
    if result.returncode and not stderr.splitlines()[-1].startswith("diffbot: "):
        return f"exit {result.returncode} without a line saying why"
    if command == "run" and result.returncode == 2 and out.exists() and any(out.iterdir()):
        return f"exit 2 left {sorted(p.name for p in out.iterdir())} in --out"
    return None


def fuzz(command: str, count: int, folder: Path, seed: int) -> dict[str, str]:
    paths = cases(count, folder / "cases", seed)
    outs = [folder / "out" / str(i) for i in range(len(paths))]
    with ThreadPoolExecutor(max_workers=2) as pool:
        verdicts = list(pool.map(lambda args: check(command, *args), zip(paths, outs)))
    return {path: verdict for path, verdict in zip(paths, verdicts) if verdict is not None}


def test_fuzzed_scenarios_sample_through_plan_and_run(tmp_path):
    """A sample for every test run: 40 cases through `plan`, 4 through `run`."""
    assert fuzz("plan", 40, tmp_path / "plan", seed=1) == {}
    assert fuzz("run", 4, tmp_path / "run", seed=2) == {}


@pytest.mark.slow
def test_fuzzed_scenarios_through_plan(tmp_path):
    """300 mutated scenarios and every odd file kind through `plan` (`pytest -m slow`)."""
    assert fuzz("plan", 300, tmp_path, seed=10) == {}


@pytest.mark.slow
def test_fuzzed_scenarios_through_run(tmp_path):
    """40 mutated scenarios and every odd file kind through `run` (`pytest -m slow`)."""
    assert fuzz("run", 40, tmp_path, seed=20) == {}
