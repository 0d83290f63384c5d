"""`diffbot bench --only planner`: every planner against the exact optimum, on sparse and dense worlds and halls,
beside pyswarms and OMPL on the same worlds; and how each planner's cost grows with the obstacles.

A plan's ratio is its length over the exact tangent-graph optimum of the same problem; every path is checked
against the clearance. OMPL's planners (the `ompl` extra) are given the PSO planner's median time on those
worlds, and 1 s. Over the same worlds and seeds, "pso shorter %" counts the plans where PSO's path is the
shorter of the two, "same length %" those where both are within a millionth of each other (the straight line, or
the same taut path), "other shorter %" the rest: the other planner's path is the shorter, or PSO found none.
"""

import dataclasses
import math
import statistics
import time

import numpy as np

from planner.exact import exact_shortest_path
from planner.ompl_planner import INSTALL, available
from planner.problem import NoPathError
from planner.pso_planner import path_cost, polylines
from planner.refine import is_valid
from sim.experiments.random_scenarios import benchmark_scenarios, dense_scenarios, growth_scenarios, hall_scenarios
from sim.experiments.tables import Table
from sim.loop.planning import default_robot, plan_scenario, problem_for

PLANNER_SEEDS = (0, 1, 2)
# The planners side by side: (label, [planner] table). pso_plain once at its defaults and once with a
# swarm of the size and coefficients the paper's ranges suggest (alpha in (0, 1), beta in [1, 2]).
PLANNER_ROWS = (
    ("pso: clusters + archive + taut refinement", {}),
    ("pso_plain: eq. 13-14 alone, 40 x 60", {"kind": "pso_plain"}),
    (
        "pso_plain: 50 x 200, alpha 0.7, beta 2 / 2",
        {
            "kind": "pso_plain",
            "pso": {"particles": 50, "iterations": 200, "inertia": 0.7, "cognitive": 2.0, "social": 2.0},
        },
    ),
    ("exact: tangent graph + Dijkstra", {"kind": "exact"}),
)
# Dense worlds and halls: the shipped PSO with and without its grid guide (what the guide buys), the paper's
# PSO alone, the exact planner.
DENSE_ROWS = (
    ("pso: clusters + archive + taut refinement + guide", {}),
    ("pso without the guide (guide_routes = 0)", {"guide_routes": 0}),
    ("pso_plain: eq. 13-14 alone, 40 x 60", {"kind": "pso_plain"}),
    ("exact: tangent graph + Dijkstra", {"kind": "exact"}),
)
# OMPL's asymptotically optimal planners, and the feasible planner most used in practice.
OMPL_ALGORITHMS = ("RRTstar", "InformedRRTstar", "BITstar", "PRMstar", "RRTConnect")
QUICK_OMPL = ("BITstar", "RRTConnect")
OMPL_LONG_BUDGET_S = 1.0
HEADER = [
    "planner",
    "plans",
    "ratio median",
    "ratio worst",
    "no path",
    "violations",
    "time median ms",
    "time max ms",
    "pso shorter %",
    "same length %",
    "other shorter %",
]
# Two plans of one problem are the same length within this ratio (both the straight line, or one class's taut path).
SAME_LENGTH = 1e-6


@dataclasses.dataclass(frozen=True)
class Planned:
    ratio: float  # length / optimum; inf for no path
    violated: bool
    seconds: float


def bench_planner(quick: bool) -> list[Table]:
    """The sparse set as always (with pyswarms), then dense worlds and halls with OMPL beside, then growth."""
    robot = default_robot()
    sparse = benchmark_scenarios(robot, count=6 if quick else 18)
    dense = dense_scenarios(robot)[:: 3 if quick else 1]
    halls = hall_scenarios(robot, count=1 if quick else 3)
    seeds = PLANNER_SEEDS[: 1 if quick else 2]
    algorithms = QUICK_OMPL if quick else OMPL_ALGORITHMS
    dense_title = f"Planners: {len(dense)} random dense 6 x 4.5 m worlds (20-45 obstacles)"
    return [
        _sparse_table(sparse, robot, algorithms),
        _family_table(dense_title, dense, seeds, robot, algorithms),
        _family_table(
            f"Planners: {len(halls)} random 20 x 15 m halls (200 obstacles)", halls, seeds, robot, algorithms
        ),
        _growth_table(robot, quick),
    ]


def _optimum(problem) -> float:
    return exact_shortest_path(problem).length


def _planned_rows(scenarios, rows, seeds, robot):
    """Every planner of `rows` on every scenario and seed: {label: [Planned]}, and the worlds as (scenario,
    problem, optimum)."""
    results: dict[str, list[Planned]] = {label: [] for label, _ in rows}
    worlds = []
    for scenario in scenarios:
        problem = problem_for(scenario, robot)
        optimum = _optimum(problem)
        worlds.append((scenario, problem, optimum))
        for label, settings in rows:
            for seed in seeds:
                results[label].append(_planned(_variant(scenario, settings), seed, robot, problem, optimum))
    return results, worlds


def _sparse_table(scenarios, robot, algorithms) -> Table:
    """The shipped planners and pyswarms' GlobalBestPSO on the sparse set, three seeds each, OMPL at PSO's time."""
    results, worlds = _planned_rows(scenarios, PLANNER_ROWS, PLANNER_SEEDS, robot)
    theirs = [
        _pyswarms_plan(problem, scenario.planner, seed, optimum)
        for scenario, problem, optimum in worlds
        for seed in PLANNER_SEEDS
    ]
    pso = results[PLANNER_ROWS[0][0]]
    rows = [_row(label, found, pso) for label, found in results.items()]
    if theirs[0] is not None:
        rows.append(_row("pyswarms GlobalBestPSO, same cost and budget as pso", theirs, pso))
    rows += _ompl_rows(worlds, PLANNER_SEEDS, robot, pso, (_median_time(pso),), algorithms)
    notes = [n for n in (_pyswarms_note(theirs), _ompl_note()) if n]
    title = (
        f"Planners: {len(scenarios)} random 4 x 3 m scenarios (4-16 obstacles) x {len(PLANNER_SEEDS)} seeds, "
        "ratio = length / exact optimum"
    )
    return Table(title, HEADER, rows, "\n".join(notes))


def _family_table(title: str, scenarios, seeds, robot, algorithms) -> Table:
    """DENSE_ROWS and OMPL at PSO's median time and at 1 s, on the same worlds and seeds."""
    results, worlds = _planned_rows(scenarios, DENSE_ROWS, seeds, robot)
    pso = results[DENSE_ROWS[0][0]]
    rows = [_row(label, found, pso) for label, found in results.items()]
    rows += _ompl_rows(worlds, seeds, robot, pso, (_median_time(pso), OMPL_LONG_BUDGET_S), algorithms)
    return Table(f"{title} x {len(seeds)} seeds, ratio = length / exact optimum", HEADER, rows, _ompl_note())


def _ompl_rows(worlds, seeds, robot, pso: list[Planned], budgets, algorithms) -> list[list]:
    """A row per OMPL planner and budget over the same worlds and seeds as `pso`; none without the extra."""
    if not available():
        return []
    rows = []
    for budget in budgets:
        for algorithm in algorithms:
            found = []
            settings = {"kind": "ompl", "ompl": {"algorithm": algorithm, "time_budget_s": round(budget, 3)}}
            for scenario, problem, optimum in worlds:
                for seed in seeds:
                    found.append(_planned(_variant(scenario, settings), seed, robot, problem, optimum))
            rows.append(_row(f"OMPL {algorithm}, {budget:.3g} s", found, pso))
    return rows


def _growth_table(robot, quick: bool) -> Table:
    """Median time and ratio against obstacle count at the halls' density, for pso, pso_plain, exact and OMPL."""
    counts = (5, 10, 20, 50) if quick else (5, 10, 20, 50, 100, 200)
    per_count = 1 if quick else 3
    planners = (("pso", {}), ("pso_plain", {"kind": "pso_plain"}), ("exact", {"kind": "exact"}))
    ompl = (f"OMPL BITstar {OMPL_LONG_BUDGET_S:g} s", {"kind": "ompl", "ompl": {"algorithm": "BITstar"}})
    if available():
        planners += (ompl,)
    rows = []
    for count, scenarios in growth_scenarios(robot, counts=counts, per_count=per_count):
        worlds = [(s, problem_for(s, robot)) for s in scenarios]
        worlds = [(s, p, _optimum(p)) for s, p in worlds]
        row: list = [count, len(worlds)]
        for _, settings in planners:
            found = [_planned(_variant(s, settings), 0, robot, p, optimum) for s, p, optimum in worlds]
            ratios = [f.ratio for f in found if math.isfinite(f.ratio)]
            row += [
                1e3 * statistics.median(f.seconds for f in found),
                f"{statistics.median(ratios):.5f}" if ratios else "-",
                f"{max(ratios):.5f}" if ratios else "-",
            ]
        rows.append(row)
    header = ["obstacles", "worlds"]
    for name, _ in planners:
        header += [f"{name} ms (median)", f"{name} ratio median", f"{name} ratio worst"]
    title = (
        "How cost grows: worlds at the halls' density (1.5 m^2 per obstacle; 3.2 x 2.4 m for 5, 20 x 15 m for 200), "
        f"{per_count} per count, seed 0"
    )
    return Table(title, header, rows, _ompl_note())


def _variant(scenario, settings: dict):
    """The scenario with a [planner] table's values over its own."""
    base = scenario.planner
    pso = dataclasses.replace(base.pso, **settings.get("pso", {}))
    ompl = dataclasses.replace(base.ompl, **settings.get("ompl", {}))
    rest = {k: v for k, v in settings.items() if k not in ("pso", "ompl")}
    return dataclasses.replace(scenario, planner=dataclasses.replace(base, pso=pso, ompl=ompl, **rest))


def _planned(scenario, seed: int, robot, problem, optimum: float) -> Planned:
    """One plan: its length over the optimum (inf for no path), whether it breaks the clearance, its time (s)."""
    started = time.perf_counter()
    try:
        plan = plan_scenario(scenario, seed, robot)
    except NoPathError:
        return Planned(math.inf, False, time.perf_counter() - started)
    return Planned(plan.length / optimum, not is_valid(problem, plan.path), plan.plan_time_s)


def _median_time(results: list[Planned]) -> float:
    return statistics.median(r.seconds for r in results)


def _row(name: str, results: list[Planned], pso: list[Planned]) -> list:
    found = [r for r in results if math.isfinite(r.ratio)]
    ratios = [r.ratio for r in found]
    times = [1e3 * r.seconds for r in results]
    same = sum(abs(p.ratio - r.ratio) <= SAME_LENGTH or p.ratio == r.ratio for p, r in zip(pso, results))
    shorter = sum(p.ratio < r.ratio - SAME_LENGTH for p, r in zip(pso, results))
    return [
        name,
        len(results),
        f"{statistics.median(ratios):.5f}" if ratios else "-",
        f"{max(ratios):.5f}" if ratios else "-",
        len(results) - len(found),
        sum(r.violated for r in found),
        statistics.median(times),
        max(times),
        "-" if results is pso else 100.0 * shorter / len(results),
        "-" if results is pso else 100.0 * same / len(results),
        "-" if results is pso else 100.0 * (len(results) - shorter - same) / len(results),
    ]


def _pyswarms_plan(problem, config, seed: int, optimum: float) -> Planned | None:
    """GlobalBestPSO minimising diffbot's cost with the same particles and iterations; None without pyswarms."""
    try:
        import pyswarms
    except ImportError:
        return None
    np.random.seed(seed)  # pyswarms draws from numpy's global generator
    lower = np.tile(problem.bounds[:2], config.waypoints)
    upper = np.tile(problem.bounds[2:], config.waypoints)
    optimizer = pyswarms.single.GlobalBestPSO(
        n_particles=config.pso.particles,
        dimensions=2 * config.waypoints,
        options={"c1": config.pso.cognitive, "c2": config.pso.social, "w": config.pso.inertia},
        bounds=(lower, upper),
    )
    started = time.perf_counter()
    _, best = optimizer.optimize(lambda x: path_cost(problem, x), iters=config.pso.iterations, verbose=False)
    elapsed = time.perf_counter() - started
    path = polylines(problem, best[None])[0]
    valid = is_valid(problem, path)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return Planned(length / optimum if valid else math.inf, False, elapsed)


def _pyswarms_note(theirs) -> str:
    return "" if theirs[0] is not None else "(pyswarms not installed: pip install -e '.[bench]' for its row)"


def _ompl_note() -> str:
    return "" if available() else f"(OMPL not installed: {INSTALL} for its rows)"
