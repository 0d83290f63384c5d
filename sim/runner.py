"""One run of `diffbot run` in a process of its own, as sweeps and suites run them: a crash, a hang or a
runaway run never takes the caller down.

Each process's software renderer gets a share of the cores (llvmpipe's LP_NUM_THREADS), so N jobs at once do
not each start a thread per core and fight over them.
"""

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True, kw_only=True)
class RunSpec:
    """What to run: a scenario file or name, a seed, --set values, where its outputs go, how much to record."""

    id: str
    scenario: str
    seed: int
    overrides: dict[str, Any]
    out: str
    record: str = "summary"
    time_limit_s: float = 600.0


@dataclass(frozen=True, kw_only=True)
class RunRecord:
    """How one run ended: status "ok" (goal reached), "failed" (exit 1) or "error"; its summary when it wrote one."""

    spec: RunSpec
    status: str
    summary: dict | None
    reason: str
    wall_s: float


def renderer_threads(jobs: int) -> int:
    """llvmpipe threads for each of `jobs` processes at once: the machine's cores shared out, at least one."""
    return max(1, (os.cpu_count() or 1) // max(jobs, 1))


def toml_literal(value: Any) -> str:
    """A --set value back as the TOML literal it came from."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    return repr(value)


def command(spec: RunSpec) -> list[str]:
    sets = [f"--set={key}={toml_literal(value)}" for key, value in spec.overrides.items()]
    return [sys.executable, "-m", "sim.cli", "run", spec.scenario, "--seed", str(spec.seed), "--out", spec.out,
            "--quiet", "--record", spec.record, *sets]  # fmt: skip


def run_one(spec: RunSpec, jobs: int = 1) -> RunRecord:
    """Run the spec in a child process within its time limit and read back what it wrote."""
    env = {**os.environ, "LP_NUM_THREADS": str(renderer_threads(jobs))}
    started = time.perf_counter()
    try:
        done = subprocess.run(
            command(spec), capture_output=True, text=True, env=env, timeout=spec.time_limit_s, stdin=subprocess.DEVNULL
        )
    except subprocess.TimeoutExpired:
        return RunRecord(spec=spec, status="error", summary=None, reason=f"time limit {spec.time_limit_s:g} s",
                         wall_s=time.perf_counter() - started)  # fmt: skip
    wall = time.perf_counter() - started
    lines = done.stderr.strip().splitlines()
    reason = lines[-1].removeprefix("diffbot: ") if lines else ""
    summary_path = Path(spec.out) / "summary.json"
    summary = json.loads(summary_path.read_text()) if done.returncode in (0, 1) and summary_path.exists() else None
    if done.returncode == 0:
        return RunRecord(spec=spec, status="ok", summary=summary, reason="", wall_s=wall)
    if done.returncode == 1:
        return RunRecord(spec=spec, status="failed", summary=summary, reason=reason, wall_s=wall)
    return RunRecord(spec=spec, status="error", summary=None, reason=reason or f"exit {done.returncode}", wall_s=wall)
