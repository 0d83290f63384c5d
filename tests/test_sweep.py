"""diffbot sweep: every combination as a row, resumed without loss or repeat, the same rows on Ray."""

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest
from test_faults import SHORT_TOML

DIFFBOT = [sys.executable, "-m", "sim.cli"]
REQUIRED = {
    "scenario",
    "seed",
    "status",
    "reached_goal",
    "collision",
    "final_position_m",
    "final_heading_deg",
    "cross_track_rms_m",
    "fused_position_rms_m",
    "detected",
    "frames",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
    "out",
}
TIMINGS = {"wall_time_s", "real_time_factor"}


@pytest.fixture
def short(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(SHORT_TOML)
    return path


def sweep(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([*DIFFBOT, "sweep", *args], capture_output=True, text=True, timeout=600, **kwargs)


def rows(folder) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def without_timings(table: list[dict[str, str]]) -> list[dict[str, str]]:
    return sorted(({k: v for k, v in r.items() if k not in TIMINGS} for r in table), key=lambda r: r["id"])


def test_a_sweep_writes_a_row_per_combination_and_a_second_call_runs_nothing(short, tmp_path):
    out = tmp_path / "sweep"
    args = (
        str(short),
        "--seeds",
        "0-1",
        "--set",
        "controller.cruise_speed=0.25,0.35",
        "--jobs",
        "2",
        "--out",
        str(out),
    )
    first = sweep(*args)
    assert first.returncode == 0, first.stderr
    table = rows(out)
    assert len(table) == 4 and REQUIRED | {"controller.cruise_speed"} <= set(table[0])
    assert {(r["seed"], r["controller.cruise_speed"]) for r in table} == {
        (s, v) for s in "01" for v in ("0.25", "0.35")
    }
    assert all(r["status"] == "ok" and r["reached_goal"] == "True" for r in table)
    assert all((out / r["out"] / "summary.json").exists() and not (out / r["out"] / "run.rrd").exists() for r in table)
    assert len(list(csv.DictReader((out / "aggregate.csv").open()))) == 2  # one row per cruise speed
    plot = cv2.imread(str(out / "aggregate.png"))
    assert plot.shape == (400, 1460, 3) and (plot != 255).any(axis=2).mean() > 0.01  # three panels, drawn on
    again = sweep(*args)
    assert again.returncode == 0
    assert rows(out) == table  # nothing run twice


def test_a_sweep_stopped_by_sigterm_resumes_with_no_run_lost_or_repeated(short, tmp_path):
    out = tmp_path / "sweep"
    args = [str(short), "--seeds", "0-3", "--out", str(out)]
    process = subprocess.Popen([*DIFFBOT, "sweep", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "results.csv").exists() or len(rows(out)) < 2:
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 143 and "Traceback" not in stderr
    partial = rows(out)
    assert 2 <= len(partial) < 4
    resumed = sweep(*args)
    assert resumed.returncode == 0, resumed.stderr
    final = rows(out)
    assert final[: len(partial)] == partial and sorted(r["seed"] for r in final) == [str(s) for s in range(4)]


@pytest.mark.parametrize(
    "args,message",
    [
        (["--set", "camera.nosuch=1"], "camera.nosuch: unknown key"),
        (["--set", "camera.fps=fast"], "not a TOML value"),
        (["--set", "camera.fps=30,true"], "camera.fps: must be a number"),
        (["--seeds", "3-1"], "range is empty"),
    ],
)
def test_sweep_bad_input_is_exit_2_before_any_run(cli, short, tmp_path, args, message):
    """In this process (the command line's main): nothing of the sweep's is written."""
    out = tmp_path / "sweep"
    code, _, stderr = cli("sweep", str(short), "--out", str(out), *args)
    assert code == 2, stderr
    assert message in stderr.strip().splitlines()[-1]
    assert not (out / "results.csv").exists()


@pytest.mark.parametrize(
    "args,message",
    [
        (["--engine", "ray", "--address", "127.0.0.1:9"], "--address 127.0.0.1:9: no Ray cluster answers"),
        (["--engine", "ray", "--address", "nonsense"], "must be HOST:PORT"),
    ],
)
def test_a_ray_address_that_is_bad_is_exit_2_before_any_run(short, tmp_path, args, message):
    """Through a process of its own (Ray is not imported into the test's)."""
    out = tmp_path / "sweep"
    result = sweep(str(short), "--out", str(out), *args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr.strip().splitlines()[-1]
    assert not (out / "results.csv").exists()


def ray_sweep(args: list[str], out: Path) -> subprocess.CompletedProcess:
    """`sweep ... --engine ray` on a local Ray instance, inside a network namespace where only loopback exists."""
    command = " ".join([*DIFFBOT, "sweep", *args, "--engine", "ray", "--out", str(out)])
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    return subprocess.run(
        ["unshare", "-n", "sh", "-c", f"ip link set lo up && {command}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )


def needs_ray_and_namespaces() -> None:
    pytest.importorskip("ray")
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-n", "true"]).returncode != 0:
        pytest.skip("no network namespaces here")


def test_the_same_sweep_on_a_local_ray_cluster_gives_the_same_rows(short, tmp_path):
    """--engine ray on a local Ray instance: the local engine's rows."""
    needs_ray_and_namespaces()
    args = [str(short), "--seeds", "1", "--set", "controller.cruise_speed=0.25,0.35"]
    local = sweep(*args, "--jobs", "2", "--out", str(tmp_path / "local"))
    assert local.returncode == 0, local.stderr
    on_ray = ray_sweep(args, tmp_path / "ray")
    assert on_ray.returncode == 0, on_ray.stderr[-3000:]
    assert without_timings(rows(tmp_path / "ray")) == without_timings(rows(tmp_path / "local"))


@pytest.mark.slow
def test_a_ray_sweep_stopped_between_a_runs_files_and_its_row_runs_that_one_again_alone(short, tmp_path):
    """Started again, the driver reruns the run with no row, anew (what it left removed), and no other."""
    needs_ray_and_namespaces()
    args = [str(short), "--seeds", "1", "--set", "controller.cruise_speed=0.25,0.35"]
    first = ray_sweep(args, tmp_path / "ray")
    assert first.returncode == 0, first.stderr[-3000:]
    before = without_timings(rows(tmp_path / "ray"))
    results = tmp_path / "ray" / "results.csv"
    lines = results.read_text().splitlines(keepends=True)
    results.write_text("".join(lines[:-1]))
    last, kept = lines[-1].split(",")[0], lines[1].split(",")[0]
    (tmp_path / "ray" / "runs" / last / "stale.txt").write_text("from the stopped driver")
    kept_summary = (tmp_path / "ray" / "runs" / kept / "summary.json").stat().st_mtime_ns
    again = ray_sweep(args, tmp_path / "ray")
    assert again.returncode == 0, again.stderr[-3000:]
    assert without_timings(rows(tmp_path / "ray")) == before
    assert sorted(p.name for p in (tmp_path / "ray" / "runs" / last).iterdir()) == ["summary.json"]
    assert (tmp_path / "ray" / "runs" / kept / "summary.json").stat().st_mtime_ns == kept_summary


def test_a_run_that_hangs_or_crashes_is_one_error_row_not_the_sweeps_end(tmp_path):
    """A controller that hangs (killed at --time-limit) and one that kills its process: two error rows with their
    reasons; beside them a run that ends at once, stopped off its goal, is a `failed` row, not an error (it takes
    its process's start-up alone, well inside the limit however busy the machine)."""
    (tmp_path / "bad.py").write_text(
        "import os, time\n"
        "class Hang:\n    done = False\n    def reset(self, path, goal):\n        pass\n"
        "    def step(self, estimate, t):\n        time.sleep(3600)\n"
        "class Crash(Hang):\n    def step(self, estimate, t):\n        os._exit(139)\n"
        "class Quits(Hang):\n    done = True\n    def step(self, estimate, t):\n        return 0.0, 0.0\n"
    )
    scenario = tmp_path / "s.toml"
    scenario.write_text(SHORT_TOML)
    out = tmp_path / "sweep"
    values = '"bad:Hang","bad:Crash","bad:Quits"'
    result = sweep(
        str(scenario), "--set", f"controller.kind={values}", "--jobs", "2", "--time-limit", "8", "--out", str(out)
    )
    assert result.returncode == 1, result.stderr
    by_kind = {r["controller.kind"]: r for r in rows(out)}
    assert by_kind["bad:Hang"]["status"] == "error" and "time limit" in by_kind["bad:Hang"]["reason"]
    assert by_kind["bad:Crash"]["status"] == "error" and "139" in by_kind["bad:Crash"]["reason"]
    assert by_kind["bad:Quits"]["status"] == "failed" and by_kind["bad:Quits"]["reached_goal"] == "False"
    assert result.stderr.strip().splitlines()[-1].startswith("diffbot: 2 of 3 runs could not run; the first, ")


def test_a_sweep_killed_as_it_begins_leaves_a_results_file_it_resumes_from(short, tmp_path):
    """SIGKILL the moment results.csv appears (empty, or with its header): the same command then runs everything."""
    out, args = tmp_path / "sweep", [str(short), "--seeds", "0", "--out", str(tmp_path / "sweep")]
    process = subprocess.Popen([*DIFFBOT, "sweep", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while not (out / "results.csv").exists() and process.poll() is None:
        time.sleep(0.001)
    process.kill()
    process.wait()
    text = (out / "results.csv").read_text()
    assert text == "" or text.startswith("id,scenario,seed,status,")
    resumed = sweep(*args)
    assert resumed.returncode == 0, resumed.stderr
    assert [r["seed"] for r in rows(out)] == ["0"]


def test_sweep_inputs_that_every_run_would_refuse_are_refused_up_front(tmp_path):
    """Seeds numpy cannot take, a --set value given twice, a sweep of absurd size: bad input, before anything runs."""
    from sim.errors import BadInput
    from sim.experiments.suite import check_writable, seed_range
    from sim.experiments.sweep import plan_sweep

    with pytest.raises(BadInput, match="2\\*\\*63"):
        seed_range(f"{2**63}-{2**63 + 1}")
    with pytest.raises(BadInput, match="camera.fps: the value 30 is given twice"):
        plan_sweep(["open"], [0], [("camera.fps", [30, 60, 30])], tmp_path, "summary", 60.0)
    with pytest.raises(BadInput, match="would make 1000000 runs"):
        plan_sweep(
            ["open"],
            [0],
            [("camera.fps", list(range(1, 1001))), ("camera.noise_std", list(range(1000)))],
            tmp_path,
            "summary",
            60.0,
        )
    with pytest.raises(BadInput, match="--junit /proc/suite.xml: cannot write a file there"):
        check_writable(Path("/proc/suite.xml"))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "args,message",
    [
        (["--out", "/etc/hostname"], "cannot create the output directory there"),
        (["--address", "127.0.0.1:9", "--out", "OUT"], "--address is for --engine ray"),
    ],
)
def test_sweep_option_misuse_is_exit_2(cli, short, tmp_path, args, message):
    args = [str(tmp_path / "out") if a == "OUT" else a for a in args]
    code, _, stderr = cli("sweep", str(short), *args)
    assert code == 2 and message in stderr.strip().splitlines()[-1]
    assert "internal error" not in stderr


def test_run_takes_one_value_per_set_and_suite_checks_its_junit_path_first(short, tmp_path):
    run = subprocess.run(
        [*DIFFBOT, "run", str(short), "--set", "camera.fps=30,60", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2 and "run takes one value" in run.stderr.strip().splitlines()[-1]
    started = time.monotonic()
    suite = subprocess.run(
        [*DIFFBOT, "suite", str(short), "--junit", str(tmp_path / "no" / "such.xml")], capture_output=True, text=True
    )
    assert suite.returncode == 2 and "--junit" in suite.stderr.strip().splitlines()[-1]
    assert time.monotonic() - started < 10  # refused before the run, not after it


@pytest.mark.slow
def test_a_sweep_on_a_cluster_that_shares_nothing_survives_a_node_killed_mid_run():
    """scripts/ray_cluster_bench.py's fault figure, smaller: a head and three 1-CPU nodes (`ray start`, each in a
    folder of its own), the driver's folder a tmpfs no node sees, node 2 killed while it runs a run; every row once,
    every summary the local engine's (the script checks, exit 0)."""
    pytest.importorskip("ray")
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-n", "true"]).returncode != 0:
        pytest.skip("no network namespaces here")
    script = Path(__file__).resolve().parent.parent / "scripts" / "ray_cluster_bench.py"
    done = subprocess.run(
        [sys.executable, str(script), "--runs", "12", "--no-speed"], capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    assert "while running a run" in done.stdout and "12 of 12" in done.stdout


@pytest.mark.slow
def test_a_ray_sweep_told_to_stop_says_so_keeps_each_row_with_its_files_and_resumes(short, tmp_path):
    """SIGTERM to a Ray sweep mid-way (ray.init puts in a SIGTERM handler of its own; the CLI's is put back): exit
    143 in one line, a folder for each row and no other, and the same command finishes it, each run once."""
    needs_ray_and_namespaces()
    out = tmp_path / "ray"
    command = " ".join([*DIFFBOT, "sweep", str(short), "--seeds", "0-29", "--engine", "ray", "--out", str(out)])
    script = f"{command} 2> {tmp_path / 'err'} & P=$!; sleep 9; kill -TERM $P; wait $P; echo $? > {tmp_path / 'rc'}"
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    stopped = subprocess.run(["unshare", "-n", "sh", "-c", f"ip link set lo up && {script}"], env=env, timeout=600)
    assert stopped.returncode == 0
    assert (tmp_path / "rc").read_text().strip() == "143"
    assert (tmp_path / "err").read_text().strip().splitlines()[-1] == "diffbot: terminated (SIGTERM)"
    held = [r["id"] for r in rows(out)]
    assert len(held) < 30 and sorted(held) == sorted(p.name for p in (out / "runs").iterdir())
    again = ray_sweep([str(short), "--seeds", "0-29"], out)
    assert again.returncode == 0, again.stderr[-3000:]
    ids = [r["id"] for r in rows(out)]
    assert len(ids) == len(set(ids)) == 30
