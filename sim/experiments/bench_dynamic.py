"""`diffbot bench --only dynamic`: the shipped worlds that move, replanned and planned once; replan time and quality at
ten obstacles, warm PSO beside a cold one at the same budget and the exact planner on the same problems; and the
loop's speed with three movers and replanning at 2 Hz against bare physics."""

import statistics
import tempfile
import time

import numpy as np

from planner.exact import exact_shortest_path
from planner.geometry import polyline_length
from planner.planners import ExactPlanner, PSOPlanner
from planner.problem import NoPathError
from sim.experiments.bare import bare_physics_rtf
from sim.experiments.tables import Table
from sim.loop.experiment import run
from sim.loop.planning import check_path
from sim.scenario.parse import load_scenario

DYNAMIC_SCENARIOS = ("crossing", "box_drop", "door", "patrol", "head_on", "overtake")
SEEDS = (0, 1, 2, 3, 4)
REPLAN_SCENARIO = "patrol"  # ten obstacles, three of them moving
# The side-by-side's budget: a fifth of the default, so that it binds where a planner is slow.
REPLAN_BUDGET_S = 0.05


class RecordingPSO(PSOPlanner):
    """The shipped PSO, keeping every replan's problem (in order) for the side-by-side below."""

    def __init__(self, config) -> None:
        super().__init__(config)
        self.problems: list = []

    def replan(self, problem, rng, budget_s):
        self.problems.append(problem)
        return super().replan(problem, rng, budget_s)


def bench_dynamic(quick: bool) -> list[Table]:
    seeds = SEEDS[:2] if quick else SEEDS
    rows = []
    for name in DYNAMIC_SCENARIOS:
        summaries = [run(load_scenario(name), seed=seed).summary for seed in seeds]
        once = run(load_scenario(name, {"planner.replan": "never"}), seed=0).summary
        times = [t for s in summaries if s["replan_time_s"] for t in (s["replan_time_s"]["median"],)]
        worst = [s["replan_time_s"]["max"] for s in summaries if s["replan_time_s"]]
        rows.append(
            [
                name,
                len(summaries),
                sum(s["reached_goal"] for s in summaries),
                sum(s["collision"] for s in summaries),
                min(s["min_clearance_m"] for s in summaries) * 1e3,
                statistics.median(s["replans"] for s in summaries),
                1e3 * statistics.median(times) if times else None,
                1e3 * max(worst) if worst else None,
                sum(s["safety_stops"] for s in summaries),
                statistics.median(s["sim_time_s"] for s in summaries),
                once["status"],
                once["min_clearance_m"] * 1e3,
            ]
        )
    header = [
        "scenario",
        "runs",
        "goal",
        "contact",
        "min clearance mm (worst)",
        "replans (median)",
        "replan ms (median of medians)",
        "replan ms (max)",
        "safety stops",
        "sim s (median)",
        "replan never: status",
        "never: min clearance mm",
    ]
    worlds = Table(
        f"Worlds that move: each shipped dynamic scenario, seeds {list(seeds)}, replan on_change", header, rows
    )
    return [worlds, _replan_table(quick), _speed_table()]


def _replan_table(quick: bool) -> Table:
    """Every replan of `patrol` runs (the problems as the loop posed them, in order), solved three ways at
    REPLAN_BUDGET_S: the shipped warm PSO, a cold PSO (a fresh swarm of the plan's size, same budget and
    candidates), and the exact planner; lengths against the exact optimum of the same problem."""
    scenario = load_scenario(REPLAN_SCENARIO)
    problems = []
    for seed in SEEDS[:1] if quick else SEEDS[:3]:
        recorder = RecordingPSO(scenario.planner)
        run(scenario, seed=seed, planner=recorder)
        problems.append(recorder.problems)
    budget = REPLAN_BUDGET_S
    results: dict[str, list] = {"warm PSO (shipped)": [], "cold PSO, same budget": [], "exact": []}
    for k, sequence in enumerate(problems):
        warm = PSOPlanner(scenario.planner)
        rng = np.random.default_rng([k, 9])
        first = True
        for problem in sequence:
            optimum = _exact(problem)
            if first:  # the warm planner starts from a plan, as in the loop
                warm.solve(problem, rng)
                first = False
            for label in results:
                results[label].append(_solved(label, problem, warm, scenario.planner, rng, budget, optimum))
    rows = []
    for label, values in results.items():
        seconds = [s for s, _ in values]
        gaps = [g for _, g in values if g is not None]
        rows.append(
            [
                label,
                len(values),
                1e3 * statistics.median(seconds),
                1e3 * max(seconds),
                sum(s > budget for s in seconds),
                len(gaps),
                statistics.median(gaps) if gaps else None,
                max(gaps) if gaps else None,
            ]
        )
    header = [
        "planner",
        "replans",
        "ms (median)",
        "ms (max)",
        "over budget",
        "paths",
        "excess over optimum % (median)",
        "excess % (max)",
    ]
    count = len(load_scenario(REPLAN_SCENARIO).obstacles)
    title = (
        f"Replanning at {count} obstacles (`{REPLAN_SCENARIO}`, 3 moving): every replan the loop made, three ways, "
        f"budget {1e3 * budget:g} ms"
    )
    return Table(title, header, rows)


def _solved(label: str, problem, warm: PSOPlanner, config, rng, budget: float, optimum: float | None) -> tuple:
    """(seconds, excess over the optimum %, None without a path) of one replan by the planner `label` names."""
    started = time.perf_counter()
    try:
        if label == "exact":
            plan = ExactPlanner(config).solve(problem, rng)
        else:
            plan = (warm if label.startswith("warm") else PSOPlanner(config)).replan(problem, rng, budget)
    except NoPathError:
        return time.perf_counter() - started, None
    seconds = time.perf_counter() - started
    check_path(problem, plan.path, label)
    return seconds, None if optimum is None else 100.0 * (polyline_length(plan.path) / optimum - 1.0)


def _exact(problem) -> float | None:
    """The exact optimum's length (m), None where there is no path."""
    try:
        return float(exact_shortest_path(problem).length)
    except NoPathError:
        return None


def _speed_table() -> Table:
    """`patrol` replanned every 0.5 s, recorded and not, and replanned on change, each beside bare physics on the same
    model with the run's own voltages replayed."""
    rows = []
    with tempfile.TemporaryDirectory() as out:
        for label, mode, folder in (
            ("replan periodic, 2 Hz, recorded", "periodic", out),
            ("replan periodic, 2 Hz, summary only", "periodic", None),
            ("replan on_change, recorded", "on_change", out),
        ):
            scenario = load_scenario(REPLAN_SCENARIO, {"planner.replan": mode, "planner.replan_period_s": 0.5})
            result = run(scenario, seed=0, out=folder)
            s = result.summary
            bare = bare_physics_rtf(scenario, result.outcome.voltages)
            rows.append(
                [
                    label,
                    "yes" if s["reached_goal"] else "NO",
                    s["sim_time_s"],
                    s["replans"],
                    s["real_time_factor"],
                    bare,
                    s["real_time_factor"] / bare,
                    s["timing"]["control_s"],
                    s["timing"]["physics_s"],
                    s["timing"]["render_s"],
                    s["timing"]["log_s"],
                ]
            )
    header = [
        "loop",
        "goal",
        "sim s",
        "replans",
        "x real time",
        "bare physics x real time",
        "loop / bare",
        "control s (replans in it)",
        "physics s",
        "render s",
        "log s",
    ]
    return Table(f"The loop with three movers (`{REPLAN_SCENARIO}`), seed 0", header, rows)
