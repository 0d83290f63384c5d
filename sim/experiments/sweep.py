"""`diffbot sweep`: every combination of scenarios x seeds x --set values, each run in a process of its own.

`DIR/results.csv` gets a row as each run finishes (flushed, so an interrupted sweep loses nothing), and the same
command skips the runs it already holds. Per-run outputs go to `DIR/runs/<id>/` (summary.json only, unless
--record full; with --rosbag, each run's ROS 2 bag too). At the end, `DIR/aggregate.csv` (and `aggregate.png` where one swept key is numeric) has,
per combination of --set values, the success rate and the median and 95th percentile of the figures.
Engines: `local` (N processes here) or `ray` (Ray tasks, one CPU each, on a cluster at --address).
"""

import csv
import itertools
import math
import os
import shutil
import signal
import socket
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sim.env import run_env
from sim.errors import BadInput
from sim.experiments.progress import ProgressLine
from sim.experiments.runner import Children, Interrupted, RunRecord, RunSpec, run_name, run_one
from sim.experiments.shipping import Returned, deliver, pack, run_shipped
from sim.experiments.sweep_plot import plot_aggregate
from sim.loop.experiment import check_rosbag, hold_signals, release_signals
from sim.loop.summary import figures
from sim.outputs.folder import FolderLock
from sim.scenario.model import ScenarioError
from sim.scenario.parse import load_scenario, resolve_path

RESULTS, AGGREGATE, PLOT = "results.csv", "aggregate.csv", "aggregate.png"
SWEEP_LOCK = ".diffbot-sweep.lock"
# How many times a run is started again when its node or worker process dies under it.
RAY_RETRIES = 3
# A sweep of more runs than this is a mistake of its --set lists (each combination is checked before any runs).
MAX_RUNS = 20_000
FIGURES = (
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
)
AGGREGATED = ("final_position_m", "cross_track_rms_m", "real_time_factor")


@dataclass(frozen=True)
class Sweep:
    """The runs a sweep command names: (key, values) per --set, and one RunSpec per combination."""

    keys: list[str]
    specs: list[RunSpec]
    scenario_names: dict[str, str]


def plan_sweep(
    scenarios: list[str],
    seeds: list[int],
    sets: list[tuple[str, list[Any]]],
    out: Path,
    record: str,
    limit: float,
    rosbag: bool = False,
) -> Sweep:
    """Every combination, each checked as a scenario before anything runs (ScenarioError: bad input)."""
    keys = [key for key, _ in sets]
    if len(set(keys)) != len(keys):
        raise BadInput(f"--set: a key given twice ({', '.join(k for k in keys if keys.count(k) > 1)})")
    for key, values in sets:
        repeated = [v for i, v in enumerate(values) if v in values[:i]]
        if repeated:
            raise BadInput(f"--set {key}: the value {repeated[0]!r} is given twice")
    runs = math.prod(len(values) for _, values in sets) * len(seeds) * len(scenarios)
    if runs > MAX_RUNS:
        raise BadInput(f"the sweep would make {runs} runs (scenarios x seeds x --set values): at most {MAX_RUNS}")
    combos = list(itertools.product(*[values for _, values in sets]))
    specs, names = [], {}
    for scenario in scenarios:
        path = str(resolve_path(scenario))
        for combo in combos:
            overrides = dict(zip(keys, combo))
            scenario = load_scenario(path, overrides)  # every key and value is checked here
            names[path] = scenario.name
            if rosbag:
                check_rosbag(scenario)
        for seed, combo in itertools.product(seeds, combos):
            overrides = dict(zip(keys, combo))
            run_id = run_name(names[path], seed, overrides)
            specs.append(
                RunSpec(
                    id=run_id,
                    scenario=path,
                    seed=seed,
                    overrides=overrides,
                    out=str(out / "runs" / run_id),
                    record=record,
                    time_limit_s=limit,
                    rosbag=rosbag,
                )
            )
    ids = [spec.id for spec in specs]
    if len(set(ids)) != len(ids):
        raise ScenarioError("two scenarios of the sweep share a name: their runs could not be told apart (rename one)")
    return Sweep(keys=keys, specs=specs, scenario_names=names)


def row(record: RunRecord, sweep: Sweep) -> dict[str, Any]:
    """The results.csv row of a finished run."""
    spec, summary = record.spec, record.summary
    values = {
        "id": spec.id,
        "scenario": sweep.scenario_names[spec.scenario],
        "seed": spec.seed,
        "status": record.status,
        **{key: spec.overrides[key] for key in sweep.keys},
    }
    measured = figures(summary) if summary else {}
    return {
        **values,
        **{key: measured.get(key) for key in FIGURES},
        "wall_time_s": round(record.wall_s, 3),
        "out": os.path.relpath(spec.out, Path(spec.out).parent.parent),
        "reason": record.reason,
        "attempts": record.attempts,
    }


def columns(sweep: Sweep) -> list[str]:
    return ["id", "scenario", "seed", "status", *sweep.keys, *FIGURES, "out", "reason", "attempts"]


def done_ids(path: Path, header: list[str]) -> set[str]:
    """Ids already in results.csv; a file with other columns is another sweep's (bad input). An empty file (a sweep
    killed as it began) holds nothing yet."""
    if not path.exists() or path.stat().st_size == 0:
        return set()
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames == [column for column in header if column != "attempts"]:
            raise BadInput(f"{path}: written before results.csv had an attempts column; use another --out")
        if reader.fieldnames != header:
            raise BadInput(f"{path}: written by a sweep with other --set keys; use another --out")
        return {r["id"] for r in reader}


def execute(sweep: Sweep, out: Path, jobs: int, engine: str, address: str | None, progress: bool) -> int:
    """Run what results.csv does not hold yet, a row each as they finish; then aggregate. The exit code."""
    with FolderLock(out, SWEEP_LOCK, "diffbot sweep"):
        header = columns(sweep)
        results = out / RESULTS
        done = done_ids(results, header)
        todo = [spec for spec in sweep.specs if spec.id not in done]
        new_file = not results.exists() or results.stat().st_size == 0
        with open(results, "a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=header)
            if new_file:  # on disk before any run starts: a sweep killed now leaves a file it can resume from
                writer.writeheader()
                handle.flush()
                os.fsync(handle.fileno())
            report = ProgressLine("sweep", len(sweep.specs), done=len(done), live=progress)

            def finished(record: RunRecord) -> None:
                writer.writerow(row(record, sweep))
                handle.flush()
                os.fsync(handle.fileno())
                report.tick(failed=record.status != "ok", note=record.spec.id)

            runner = run_local if engine == "local" else run_ray
            runner(todo, jobs, address, finished)
            report.close()
        rows = read_rows(results)
    print(aggregate(rows, sweep.keys, out))
    errors = [r for r in rows if r["status"] == "error"]
    if errors:
        print(
            f"diffbot: {len(errors)} of {len(rows)} runs could not run; the first, {errors[0]['id']}: "
            f"{errors[0]['reason']}",
            file=sys.stderr,
        )
        return 1
    return 0


def run_local(todo: list[RunSpec], jobs: int, address: str | None, finished) -> None:
    """N child processes at once; Ctrl-C or SIGTERM stop them all, and their runs stay to do."""
    children = Children()
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        pending = {pool.submit(run_one, spec, children) for spec in todo}
        try:
            while pending:
                complete, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                for future in complete:
                    try:
                        finished(future.result())
                    except Interrupted:
                        pass
        finally:
            if pending:
                children.stop()
                for future in pending:
                    future.cancel()


def run_ray(todo: list[RunSpec], jobs: int, address: str | None, finished) -> None:
    """Each run a Ray task of one CPU on the cluster (ray.init(address)), its input shipped as data and its outputs
    back the same way (sim/experiments/shipping.py): no node needs the driver's files. A task lost with its node or
    its worker process is started again (elsewhere, where the node is gone), RAY_RETRIES times at most, then is an
    error row saying so; its row counts the attempts. The driver writes each run's files, then its row, with Ctrl-C
    and SIGTERM held in between."""
    import ray

    remote = ray.remote(num_cpus=1, max_retries=0)(run_shipped)  # the driver retries, and so knows the attempts
    for spec in todo:  # what a driver stopped before a run's row left of it (its row is to come, with it whole)
        shutil.rmtree(spec.out, ignore_errors=True)
    tasks: dict = {}  # ref -> (its shipment, its attempt)

    def start(shipment, attempt: int) -> None:
        tasks[remote.remote(shipment)] = (shipment, attempt)

    for spec in todo:
        start(pack(spec), 1)
    try:
        while tasks:
            ready, _ = ray.wait(list(tasks), num_returns=1, timeout=0.5)
            for ref in ready:
                shipment, attempt = tasks.pop(ref)
                try:
                    returned = ray.get(ref)
                except ray.exceptions.RayTaskError as error:  # the task itself raised: again would do the same
                    returned = _error(shipment.spec, f"the task failed ({error.cause!r})", attempt)
                except ray.exceptions.RayError as error:  # lost with its node or its worker
                    if attempt <= RAY_RETRIES:
                        start(shipment, attempt + 1)
                        continue
                    returned = _error(
                        shipment.spec, f"lost on the cluster {attempt} times ({type(error).__name__})", attempt
                    )
                else:
                    returned = Returned(record=replace(returned.record, attempts=attempt), files=returned.files)
                held = hold_signals()
                try:
                    deliver(returned)
                    finished(returned.record)
                finally:
                    if held is not None:
                        release_signals(held)
    finally:
        for ref in tasks:
            ray.cancel(ref, force=True)


def _error(spec: RunSpec, reason: str, attempts: int) -> Returned:
    return Returned(
        RunRecord(spec=spec, status="error", summary=None, reason=reason, wall_s=0.0, attempts=attempts), {}
    )


def connect_ray(address: str | None) -> None:
    """Ray itself, and a connection to the cluster, before any run starts: else bad input naming the extra or address."""
    try:
        import ray
    except ImportError:
        raise BadInput("--engine ray needs Ray, an optional extra: pip install 'diffbot[ray]'") from None
    _probe(address)
    # ray.init puts in a SIGTERM handler of its own (sys.exit, no line, no resume point said): the CLI's is put back.
    on_sigterm = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None
    try:
        ray.init(
            address=address,
            include_dashboard=False,
            log_to_driver=False,
            logging_level="ERROR",
            runtime_env={"env_vars": run_env()},
        )
    except Exception as error:  # Ray raises several types for an unreachable cluster
        raise BadInput(
            f"--address {address}: cannot connect to a Ray cluster ({type(error).__name__}: {error})"
        ) from None
    finally:
        if on_sigterm is not None:
            signal.signal(signal.SIGTERM, on_sigterm)


def _probe(address: str | None, timeout_s: float = 5.0) -> None:
    """A host:port address must answer a TCP connection: Ray itself retries an unreachable one for minutes."""
    if address is None or address in ("auto", "local"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise BadInput(f"--address {address}: must be HOST:PORT, ray://HOST:PORT, auto or local")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as error:
        raise BadInput(f"--address {address}: no Ray cluster answers there ({error.strerror or error})") from None


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def aggregate(rows: list[dict[str, str]], keys: list[str], out: Path) -> str:
    """Per combination of --set values: runs, success rate, median and p95 of each figure; aggregate.csv (and .png)."""
    groups: dict[tuple, list[dict[str, str]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[key] for key in keys), []).append(r)
    header = [*keys, "runs", "success_rate"] + [f"{f}_{q}" for f in AGGREGATED for q in ("median", "p95")]
    table = []
    for combo, members in groups.items():
        line: list[Any] = [*combo, len(members), sum(m["status"] == "ok" for m in members) / len(members)]
        for figure in AGGREGATED:
            values = [v for v in (_number(m[figure]) for m in members) if v is not None]
            line += [float(np.median(values)), float(np.percentile(values, 95))] if values else [None, None]
        table.append(line)
    with open(out / AGGREGATE, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(
            [["" if v is None else (round(v, 6) if isinstance(v, float) else v) for v in r] for r in table]
        )
    numeric = [i for i, key in enumerate(keys) if all(_number(r[i]) is not None for r in table)]
    if len(keys) == 1 and numeric:
        plot_aggregate(keys[0], table, out / PLOT)
    return _text_table(header, table)


def _text_table(header: list[str], table: list[list]) -> str:
    def cell(v) -> str:
        return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))

    cells = [header] + [[cell(v) for v in r] for r in table]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells)
