"""One run of `diffbot run` in a process of its own, as sweeps and suites run them: a crash, a hang or a
runaway run never takes the caller down.

Each process gets sim/env.py's run_env(): its software renderer and OpenCV on one thread, and its frames captured
inline, so N jobs at once take a core each and never start a thread or a process per core to fight over.
"""

import json
import re
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.env import child_env
from sim.outputs.folder import SUMMARY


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
    rosbag: bool = False  # also the run's ROS 2 bag, out/rosbag/


@dataclass(frozen=True, kw_only=True)
class RunRecord:
    """How one run ended: status "ok" (goal reached), "failed" (exit 1) or "error"; its summary when it wrote one."""

    spec: RunSpec
    status: str
    summary: dict | None
    reason: str
    wall_s: float
    attempts: int = 1  # how many times it was started: more than 1 where a cluster's node died under it


def run_name(scenario: str, seed: int, overrides: dict[str, Any]) -> str:
    """A run's id, readable and safe as a folder name: paper_s3_camera.fps=60."""
    parts = [scenario, f"s{seed}"] + [f"{key}={value}" for key, value in overrides.items()]
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "_".join(parts))[:200]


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
    return [
        sys.executable,
        "-m",
        "sim.cli",
        "run",
        spec.scenario,
        "--seed",
        str(spec.seed),
        "--out",
        spec.out,
        "--quiet",
        "--record",
        spec.record,
        *(["--rosbag"] if spec.rosbag else []),
        *sets,
    ]


class Interrupted(Exception):
    """The run was stopped from outside (the sweep is shutting down); it leaves no row, so a resume reruns it."""


def run_one(spec: RunSpec, children: "Children | None" = None) -> RunRecord:
    """Run the spec in a child process within its time limit and read back what it wrote."""
    env = child_env()
    started = time.perf_counter()
    process = subprocess.Popen(
        command(spec), stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, env=env
    )
    if children is not None and not children.add(process):
        process.kill()  # started as the sweep stops: it has done nothing worth closing
    try:
        _, stderr = process.communicate(timeout=spec.time_limit_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        return RunRecord(
            spec=spec,
            status="error",
            summary=None,
            reason=f"time limit {spec.time_limit_s:g} s",
            wall_s=time.perf_counter() - started,
        )
    finally:
        if children is not None:
            children.discard(process)
    if children is not None and children.stopping:
        raise Interrupted(spec.id)
    wall = time.perf_counter() - started
    code, lines = process.returncode, stderr.strip().splitlines()
    reason = lines[-1].removeprefix("diffbot: ") if lines else ""
    summary_path = Path(spec.out) / SUMMARY
    summary = json.loads(summary_path.read_text()) if code in (0, 1) and summary_path.exists() else None
    if code == 0:
        return RunRecord(spec=spec, status="ok", summary=summary, reason="", wall_s=wall)
    if code == 1:
        return RunRecord(spec=spec, status="failed", summary=summary, reason=reason, wall_s=wall)
    return RunRecord(spec=spec, status="error", summary=None, reason=reason or f"exit {code}", wall_s=wall)


class Children:
    """The run processes alive now, so that a sweep told to stop can stop them (each closes its recording)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.alive: set[subprocess.Popen] = set()
        self.stopping = False

    def add(self, process: subprocess.Popen) -> bool:
        """Track a process; False if the sweep is already stopping (the caller ends it)."""
        with self.lock:
            self.alive.add(process)
            return not self.stopping

    def discard(self, process: subprocess.Popen) -> None:
        with self.lock:
            self.alive.discard(process)

    def stop(self) -> None:
        """SIGTERM every run still going, and wait for each to close its outputs."""
        with self.lock:
            self.stopping = True
            alive = list(self.alive)
        for process in alive:
            process.terminate()
        for process in alive:
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
