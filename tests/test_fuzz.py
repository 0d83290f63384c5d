"""Fuzzing the CLI with mutated scenarios: never a traceback, a hang, an unknown exit code, a silent failure,
or a file left behind by a refused input."""

import contextlib
import io
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fuzz import cases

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
