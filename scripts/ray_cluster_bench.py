"""A sweep on a real multi-node Ray cluster on this machine that shares nothing with its driver (issue 45's figures;
the ray extra):

1. a head node (no CPUs) and three 1-CPU worker nodes (`ray start`), each started in a folder of its own; the driver
   runs in a mount namespace of its own where its folder (the scenario, its plug-in, --out) is a tmpfs that no node
   can see, so a path shared by accident fails the run. One worker node is killed (SIGKILL, raylet and workers)
   --kill-after s into the sweep. The rows: each run once, none missing; every summary equal to the local
   engine's for the same id, timings aside.
2. two 1-CPU worker nodes against `--jobs 2` locally, the same sweep: wall time side by side.

Everything runs in a network namespace where only loopback exists: the script re-runs itself under `unshare -n`
unless it is in one already. Exit 1 if a check fails.

    .venv/bin/python scripts/ray_cluster_bench.py [--runs 24] [--kill-after 5] [--no-speed | --no-faults]
"""

import argparse
import csv
import json
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
TIMINGS = {"plan_time_s", "wall_time_s", "real_time_factor", "timing", "replan_time_s"}
HEAD_PORT = 6379
# The short scenario of the tests, with a controller of the user's beside it (shipped with each run).
SCENARIO = (ROOT / "tests" / "test_faults.py").read_text().split('SHORT_TOML = """', 1)[1].split('"""', 1)[0]
MODULE = """from sim.control.pure_pursuit import PurePursuitController
from sim.control.samson import ControllerConfig


class Mine(PurePursuitController):
    def __init__(self):
        super().__init__(ControllerConfig(kind="pure_pursuit"))
"""
# Ray finds a dead node in about 3 s instead of 30.
RAY_ENV = {
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_health_check_period_ms": "1000",
    "RAY_health_check_failure_threshold": "3",
}


def isolated() -> bool:
    """Whether this process sees no network interface but loopback (`ip -o link`: /sys keeps the host's list)."""
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout.splitlines()
    return [line.split(":")[1].strip() for line in links] == ["lo"]


def ray(*args: str, cwd: Path) -> None:
    subprocess.run([str(BIN / "ray"), *args], cwd=cwd, check=True, capture_output=True, env={**os.environ, **RAY_ENV})


def start_cluster(folder: Path, workers: int, head_cpus: int = 0) -> None:
    """A head with no CPUs and `workers` 1-CPU nodes, each started in a folder of its own (its workers' cwd). Ray's
    session files go under the folder too, not /tmp/ray, where a plain ray.init() elsewhere would find this cluster."""
    for name in ["head", *(f"node{i}" for i in range(1, workers + 1))]:
        (folder / name).mkdir(parents=True, exist_ok=True)
    temp = f"--temp-dir={folder / 'ray'}"
    ray(
        "start", "--head", f"--port={HEAD_PORT}", "--num-cpus=0", "--include-dashboard=false", temp, cwd=folder / "head"
    )
    for i in range(1, workers + 1):
        ray(
            "start",
            f"--address=127.0.0.1:{HEAD_PORT}",
            "--num-cpus=1",
            f"--node-manager-port={HEAD_PORT + 10 + i}",
            temp,
            cwd=folder / f"node{i}",
        )


def stop_cluster(folder: Path) -> None:
    subprocess.run([str(BIN / "ray"), "stop", "--force"], cwd=folder, capture_output=True)


def running_a_run(i: int) -> bool:
    """Whether node i has a worker running a run now (a child of its raylet named for the task)."""
    raylet = subprocess.run(["pgrep", "-f", f"node.manager.port.{HEAD_PORT + 10 + i}"], capture_output=True, text=True)
    for pid in raylet.stdout.split():
        found = subprocess.run(["pgrep", "-P", pid, "-f", "ray::run_shipped"], capture_output=True, text=True).stdout
        if found.strip():
            return True
    return False


def kill_node(i: int) -> int:
    """SIGKILL node i's raylet and every process of its (matched by its node manager port); how many."""
    pattern = f"node.manager.port.{HEAD_PORT + 10 + i}"
    found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
    subprocess.run(["pkill", "-9", "-f", pattern])
    return len(found)


def sweep_args(runs: int) -> list[str]:
    seeds = max(1, runs // 2)
    return ["short.toml", "--seeds", f"0-{seeds - 1}", "--set", 'controller.kind="mine:Mine"', "--set",
            "controller.cruise_speed=0.25,0.3"]  # fmt: skip


def driver(folder: Path, args: list[str], out: Path, hidden: bool) -> tuple[float, subprocess.CompletedProcess]:
    """The sweep from a folder holding the scenario and its plug-in; hidden: that folder a tmpfs in a mount namespace
    of the driver's own, copied out to `out` at the end. Its wall time."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "short.toml").write_text(SCENARIO)
    (folder / "mine.py").write_text(MODULE)
    command = " ".join(shlex.quote(a) for a in [str(BIN / "diffbot"), "sweep", *args, "--out", "out"])
    if hidden:
        script = (
            f"mount -t tmpfs tmpfs {folder} && cd {folder} && printf %s {shlex.quote(SCENARIO)} > short.toml && "
            f"printf %s {shlex.quote(MODULE)} > mine.py && {command}; code=$?; cp -r out {out}; exit $code"
        )
        argv = ["unshare", "-m", "--propagation", "private", "sh", "-c", script]
    else:
        argv = ["sh", "-c", f"cd {folder} && {command} && cp -r out {out}"]
    started = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, env={**os.environ, **RAY_ENV})
    return time.perf_counter() - started, done


def rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def timeless(value):
    if isinstance(value, dict):
        return {k: timeless(v) for k, v in value.items() if k not in TIMINGS}
    if isinstance(value, list):
        return [timeless(v) for v in value]
    return value


def summaries(out: Path) -> dict[str, dict]:
    return {p.parent.name: timeless(json.loads(p.read_text())) for p in (out / "runs").glob("*/summary.json")}


def faults(scratch: Path, runs: int, kill_after: float) -> tuple[list[str], bool]:
    """Figure 1: three nodes, one killed; the rows and summaries against the local engine's."""
    local_wall, local = driver(scratch / "local", [*sweep_args(runs), "--jobs", "2"], scratch / "local_out", False)
    if local.returncode != 0:
        return [f"local sweep failed: {local.stderr.strip()[-500:]}"], False
    start_cluster(scratch / "cluster", 3)
    try:
        args = [*sweep_args(runs), "--engine", "ray", "--address", f"127.0.0.1:{HEAD_PORT}"]
        env = {**os.environ, **RAY_ENV}
        folder, out = scratch / "driver", scratch / "ray_out"
        folder.mkdir()
        command = " ".join(shlex.quote(a) for a in [str(BIN / "diffbot"), "sweep", *args, "--out", "out"])
        script = (
            f"mount -t tmpfs tmpfs {folder} && cd {folder} && printf %s {shlex.quote(SCENARIO)} > short.toml && "
            f"printf %s {shlex.quote(MODULE)} > mine.py && {command}; code=$?; cp -r out {out}; exit $code"
        )
        started = time.perf_counter()
        process = subprocess.Popen(
            ["unshare", "-m", "--propagation", "private", "sh", "-c", script],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        time.sleep(kill_after)
        while not running_a_run(2) and process.poll() is None:  # killed mid-run, so that a task must move
            time.sleep(0.05)
        killed_at = time.perf_counter() - started
        busy = process.poll() is None
        killed = kill_node(2)
        _, stderr = process.communicate(timeout=900)
        wall = time.perf_counter() - started
    finally:
        stop_cluster(scratch / "cluster")
    what = "while running a run" if busy else "after the sweep ended (nothing moved)"
    lines = [
        f"{runs} runs, 3 one-CPU nodes, node 2 killed {killed_at:.1f} s in, {what} ({killed} raylet): {wall:.1f} s"
    ]
    if process.returncode != 0:
        return lines + [f"ray sweep exit {process.returncode}: {stderr.strip()[-800:]}"], False
    got, want = rows(out), rows(scratch / "local_out")
    ids = [r["id"] for r in got]
    once = len(ids) == len(set(ids)) == len(want) and set(ids) == {r["id"] for r in want}
    ours, theirs = summaries(out), summaries(scratch / "local_out")
    equal = sum(ours.get(k) == v for k, v in theirs.items())
    lines.append(
        f"  rows: {len(got)} ({len(set(ids))} ids, each once: {once}); statuses {sorted({r['status'] for r in got})}"
    )
    attempts = [int(r["attempts"]) for r in got]
    moved = [r["id"] for r in got if int(r["attempts"]) > 1]
    lines.append(
        f"  attempts: {attempts.count(1)} runs once, {len(moved)} again after the node died: {', '.join(moved)}"
    )
    lines.append(f"  summaries equal to the local engine's (timings aside): {equal} of {len(theirs)}")
    leaked = [p for p in (scratch / "cluster").rglob("*") if p.name in ("short.toml", "mine.py", "results.csv")]
    lines.append(f"  files of the driver's found in the nodes' folders: {len(leaked)}")
    ok = (
        busy
        and moved
        and once
        and equal == len(theirs) == runs
        and not leaked
        and all(r["status"] == "ok" for r in got)
    )
    return lines, ok


def speed(scratch: Path, runs: int, repeats: int) -> list[str]:
    """Figure 2: two 1-CPU nodes against --jobs 2 here, the same sweep, interleaved `repeats` times (one cluster,
    started before: each Ray sweep's wall has its driver's connection in it)."""
    walls: dict[str, list[float]] = {"here": [], "ray": []}
    own: dict[str, list[float]] = {"here": [], "ray": []}
    start_cluster(scratch / "s_cluster", 2)
    try:
        for i in range(repeats):
            wall, local = driver(scratch / f"s_local{i}", [*sweep_args(runs), "--jobs", "2"], scratch / f"l{i}", False)
            args = [*sweep_args(runs), "--engine", "ray", "--address", f"127.0.0.1:{HEAD_PORT}"]
            ray_wall, on_ray = driver(scratch / f"s_driver{i}", args, scratch / f"r{i}", True)
            if local.returncode or on_ray.returncode:
                return [f"speed: a sweep failed ({local.stderr.strip()[-300:]} {on_ray.stderr.strip()[-300:]})"]
            walls["here"].append(wall)
            walls["ray"].append(ray_wall)
            for name, out in (("here", scratch / f"l{i}"), ("ray", scratch / f"r{i}")):
                own[name].append(sum(float(r["wall_time_s"]) for r in rows(out)))
    finally:
        stop_cluster(scratch / "s_cluster")
    here, there = statistics.median(walls["here"]), statistics.median(walls["ray"])
    return [
        f"{runs} runs, median of {repeats} interleaved: --jobs 2 here {here:.1f} s, two 1-CPU Ray nodes {there:.1f} s "
        f"({there / here:.2f} of here; each: {', '.join(f'{r / h:.2f}' for h, r in zip(walls['here'], walls['ray']))})",
        f"  the runs' own process times summed: {statistics.median(own['here']):.1f} s here, "
        f"{statistics.median(own['ray']):.1f} s on the nodes",
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--kill-after", type=float, default=5.0)
    parser.add_argument("--no-speed", action="store_true", help="the fault figure alone")
    parser.add_argument("--no-faults", action="store_true", help="the speed figure alone")
    parser.add_argument("--repeats", type=int, default=3, help="the speed figure's sweeps, each way")
    args = parser.parse_args()
    if not isolated() and not os.environ.get("DIFFBOT_ISOLATED"):
        if shutil.which("unshare") is None:
            print("ray_cluster_bench: needs `unshare -n` (a network namespace of its own)", file=sys.stderr)
            return 2
        script = f"ip link set lo up && exec {sys.executable} {Path(__file__).resolve()} " + " ".join(sys.argv[1:])
        env = {**os.environ, "DIFFBOT_ISOLATED": "1"}  # once in, never again (whatever `ip` says)
        return subprocess.run(["unshare", "-n", "sh", "-c", script], cwd=ROOT, env=env).returncode
    with tempfile.TemporaryDirectory(prefix="ray-cluster-") as tmp:
        lines, ok = faults(Path(tmp), args.runs, args.kill_after) if not args.no_faults else ([], True)
        if not args.no_speed:
            lines += speed(Path(tmp), args.runs, args.repeats)
    print("\n".join(lines))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
