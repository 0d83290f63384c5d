"""The paper's planner: PSO over the waypoints of a polyline from start to goal, cost = length, clearance a hard rule.

Each particle is a polyline start -> K waypoints -> goal. Feasibility is decided exactly
(segment-to-circle distances). The cost follows Deb's feasibility rules: a feasible path costs its
length, an infeasible one costs more than any feasible path could, plus its total penetration,
so the swarm first finds the free space and then shortens within it. Particles start spread across
homotopy classes (each bent through a random via point), and the swarm is split into clusters that
never talk, so several classes stay alive. Every position the swarms visit is an archive: the best
homotopy classes in it are rebuilt as taut paths (planner/refine.py), and the shortest valid one wins.
"""

import time
from dataclasses import dataclass, replace

import numpy as np

from planner.config import PlannerConfig
from planner.geometry import polyline_length, segment_penetration
from planner.guide import guide_routes
from planner.path import densify
from planner.problem import NoPathError, Problem
from planner.pso import PSOResult, pso
from planner.refine import class_path, homotopy_signature, is_valid, refine


@dataclass(frozen=True)
class Plan:
    path: np.ndarray  # (n, 2) from start to goal, <= spacing between points
    length: float
    inflation: float
    plan_time_s: float
    iterations: int  # over all swarms run
    evaluations: int
    cost_history: np.ndarray  # (swarms * (iterations + 1),) gbest cost after each iteration of each swarm; (0,) if none
    swarm: np.ndarray | None  # (iterations + 1, n_particles, K + 2, 2) the last swarm's polylines per iteration

    @classmethod
    def of_path(
        cls,
        problem: Problem,
        path: np.ndarray,
        plan_time_s: float,
        *,
        iterations: int = 0,
        evaluations: int = 0,
        cost_history: np.ndarray | None = None,
        swarm: np.ndarray | None = None,
    ) -> "Plan":
        """The plan of a path (n, 2) for this problem: its length and the clearance it keeps; no history by default."""
        return cls(
            path=path,
            length=polyline_length(path),
            inflation=problem.inflation,
            plan_time_s=plan_time_s,
            iterations=iterations,
            evaluations=evaluations,
            cost_history=np.zeros(0) if cost_history is None else cost_history,
            swarm=swarm,
        )


def swarm_polylines(problem: Problem, run) -> np.ndarray:
    """A swarm's positions over its iterations as polylines (iterations + 1, n_particles, K + 2, 2)."""
    positions = run.positions
    return polylines(problem, positions.reshape(-1, positions.shape[-1])).reshape(*positions.shape[:2], -1, 2)


def polylines(problem: Problem, x: np.ndarray) -> np.ndarray:
    """Particles (n, 2K) to polylines (n, K + 2, 2) from start to goal."""
    n = len(x)
    inner = x.reshape(n, -1, 2)
    ends = np.broadcast_to(problem.start_xy, (n, 1, 2)), np.broadcast_to(problem.goal_xy, (n, 1, 2))
    return np.concatenate([ends[0], inner, ends[1]], axis=1)


def worst_length(problem: Problem, waypoints: int) -> float:
    """No polyline with this many waypoints inside the bounds is longer: the cost floor of an infeasible particle (m)."""
    return (waypoints + 1) * float(np.hypot(*(problem.bounds[2:] - problem.bounds[:2])))


def path_cost(problem: Problem, x: np.ndarray) -> np.ndarray:
    """Deb-rule cost of particles (n, 2K): length if clear, else a bound on any length plus the penetration (m)."""
    pts = polylines(problem, x)
    lengths = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    circles = problem.inflated
    if len(circles) == 0:
        return lengths
    penetration = segment_penetration(pts[:, :-1], pts[:, 1:], circles).sum(axis=(1, 2))
    return np.where(penetration > 0.0, worst_length(problem, pts.shape[1] - 2) + penetration, lengths)


def initial_swarm(problem: Problem, particles: int, waypoints: int, rng: np.random.Generator) -> np.ndarray:
    """Particles (n, 2K): the straight line, then polylines bent through random via points across the region."""
    lo, hi = problem.bounds[:2], problem.bounds[2:]
    vias = rng.uniform(lo, hi, size=(particles, 2))
    vias[0] = 0.5 * (problem.start_xy + problem.goal_xy)
    fractions = (np.arange(1, waypoints + 1) / (waypoints + 1))[None, :, None]
    # Place the waypoints evenly along start -> via -> goal by arc length.
    first = np.hypot(*(vias - problem.start_xy).T)[:, None, None]
    second = np.hypot(*(problem.goal_xy - vias).T)[:, None, None]
    s = fractions * (first + second)
    on_first = s <= first
    along_first = problem.start_xy + (vias[:, None] - problem.start_xy) * (s / np.maximum(first, 1e-12))
    along_second = vias[:, None] + (problem.goal_xy - vias[:, None]) * ((s - first) / np.maximum(second, 1e-12))
    points = np.where(on_first, along_first, along_second)
    return points.reshape(particles, -1)


def plan_path(problem: Problem, config: PlannerConfig, rng: np.random.Generator) -> Plan:
    """Plan with PSO, refine the best, and return a valid path; raises NoPathError if none is found.

    The guide's routes (planner/guide.py), pulled taut, stand beside the swarm's candidates; a further swarm is
    started only while neither the swarm nor the guide has found a way."""
    started = time.perf_counter()
    memo: dict = {}
    guided = guided_paths(problem, config, memo)
    lower = np.tile(problem.bounds[:2], config.waypoints)
    upper = np.tile(problem.bounds[2:], config.waypoints)
    runs = []
    for _ in range(1 + config.restarts):
        swarm = initial_swarm(problem, config.pso.particles, config.waypoints, rng)
        runs.append(pso(lambda x: path_cost(problem, x), lower, upper, swarm, config.pso, rng))
        if guided or (runs[-1].costs < worst_length(problem, config.waypoints)).any():
            break
    path = _best_refined(problem, runs, config, guided, memo)
    if path is None:
        raise NoPathError(f"PSO found no path keeping {problem.inflation:.3f} m from the obstacles")
    return _plan_of_runs(problem, path, started, runs)


# A guide route is pulled taut through points this far apart (m): its cells' centres are coarser than that anyway.
GUIDE_TAUT_SPACING_M = 0.06


def guided_paths(problem: Problem, config: PlannerConfig, memo: dict) -> list[np.ndarray]:
    """The valid paths the guide's routes lead to: each route pulled taut, and the taut path of its class."""
    paths = []
    for route in guide_routes(problem, config.guide_routes):
        taut = refine(problem, route, config.spacing_m, taut_spacing=GUIDE_TAUT_SPACING_M)
        if is_valid(problem, taut):
            paths.append(taut)
        if len(problem.obstacles):
            signature = homotopy_signature(problem, route[None])[0]
            built = class_path(problem, signature, config.spacing_m, memo=memo)
            if built is not None:
                paths.append(built)
    return paths


def _plan_of_runs(problem: Problem, path: np.ndarray, started: float, runs: list[PSOResult]) -> Plan:
    return Plan.of_path(
        problem,
        path,
        time.perf_counter() - started,
        iterations=sum(len(run.positions) - 1 for run in runs),
        evaluations=sum(run.evaluations for run in runs),
        cost_history=np.concatenate([run.cost_history for run in runs]),
        swarm=swarm_polylines(problem, runs[-1]),
    )


# A replan's swarm stops at this share of its budget; pulling its candidates taut takes the rest.
REPLAN_PSO_SHARE = 0.4
# Classes of the swarm's archive a replan rebuilds as taut paths (each costs a few milliseconds), and the share of
# its swarm that starts from the last swarm's personal bests (the rest from fresh via points, so that a way the
# world has just opened is seen).
REPLAN_CANDIDATES, WARM_SHARE = 1, 0.75
# A warm swarm starts near its answer: this many particles and iterations settle it (the budget may stop it sooner).
REPLAN_PARTICLES, REPLAN_ITERATIONS = 24, 6


def replan_path(
    problem: Problem,
    config: PlannerConfig,
    rng: np.random.Generator,
    budget_s: float,
    last: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[Plan, tuple[np.ndarray, np.ndarray]]:
    """Plan again from problem.start within budget_s of wall clock, warm: the swarm starts from the last plan's
    best path and its swarm's personal bests `last` ((n, 2), (m, K + 2, 2)), each cut to what lies ahead of the new
    start, beside fresh particles. Anytime: candidates are pulled taut in order of promise (the last path's
    remainder, the swarm's best feasible polyline, the best homotopy classes it visited) while the budget lasts,
    and the shortest valid one is returned. Returns the plan and what the next replan warms from; raises
    NoPathError if no candidate is valid. Without `last`, a cold PSO at the same budget."""
    started = time.perf_counter()
    k = config.waypoints
    if last is None:  # cold: a fresh swarm of the plan's own size, iterating while the budget lets it
        path = None
        n, iterations = config.pso.particles, config.pso.iterations
        swarm = initial_swarm(problem, n, k, rng)
    else:
        path, bests = last
        n, iterations = min(config.pso.particles, REPLAN_PARTICLES), min(config.pso.iterations, REPLAN_ITERATIONS)
        warm = [ahead(problem.start_xy, path[None], k), ahead(problem.start_xy, bests[: int(WARM_SHARE * n) - 1], k)]
        warm_swarm = np.concatenate(warm).reshape(-1, 2 * k)
        swarm = np.concatenate([warm_swarm, initial_swarm(problem, n - len(warm_swarm), k, rng)])
    lower, upper = np.tile(problem.bounds[:2], k), np.tile(problem.bounds[2:], k)
    deadline = started + REPLAN_PSO_SHARE * budget_s
    swarm_config = replace(config.pso, particles=n, iterations=iterations, neighbours=min(config.pso.neighbours, n))
    run = pso(lambda x: path_cost(problem, x), lower, upper, swarm, swarm_config, rng, deadline)
    best = None
    for candidate, loose in _replan_candidates(problem, path, run, config):
        if best is not None and time.perf_counter() - started >= budget_s:
            break
        if candidate is not None and is_valid(problem, candidate):
            if loose:
                candidate = refine(problem, candidate, config.spacing_m, taut_spacing=REPLAN_TAUT_SPACING_M)
            if best is None or polyline_length(candidate) < polyline_length(best):
                best = candidate
    if best is None:
        raise NoPathError(f"PSO found no path keeping {problem.inflation:.3f} m from the obstacles")
    plan = _plan_of_runs(problem, best, started, [run])
    return plan, (best, polylines(problem, run.personal_best))


# A replan's candidates are pulled taut through points this far apart (m), their own vertices among them.
REPLAN_TAUT_SPACING_M = 0.06


def _replan_candidates(problem: Problem, path: np.ndarray | None, run: PSOResult, config: PlannerConfig):
    """A replan's candidate paths, most promising first, each with whether it is still to be pulled taut (None for
    one that cannot be built): the last path's remainder, rejoined a little ahead (warm only); the swarm's best
    feasible polyline; then the taut paths of the best classes in its archive."""
    if path is not None:
        yield rejoined(problem.start_xy, path, config.spacing_m), False
    best = polylines(problem, run.personal_best)
    feasible = run.personal_cost < worst_length(problem, config.waypoints)
    if feasible.any():
        yield best[int(np.argmin(np.where(feasible, run.personal_cost, np.inf)))], True
    if len(problem.obstacles):
        archive, _, score = _archive(problem, [run], config.waypoints)
        for signature in classes_best_first(problem, archive, score, REPLAN_CANDIDATES):
            yield class_path(problem, signature, config.spacing_m), False


def remaining(start: np.ndarray, path: np.ndarray) -> np.ndarray:
    """The part of a path (n, 2) ahead of its point nearest to `start`, from `start`: [start, ..., path's end]."""
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.sum((start - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-18), 0.0, 1.0)
    nearest = a + t[:, None] * ab
    k = int(np.argmin(np.hypot(*(nearest - start).T)))
    return np.vstack([start, nearest[k : k + 1], path[k + 1 :]])


# A path in force is rejoined this far (m) past the robot's nearest point on it: far enough that the new path leaves
# along it, not across it to a point millimetres off.
REJOIN_M = 0.1


def rejoined(start: np.ndarray, path: np.ndarray, spacing: float) -> np.ndarray:
    """What is left of a path (n, 2) from `start`: a straight piece from `start` to the path REJOIN_M past its point
    nearest to `start` (to its end, if that is nearer), then on along the path."""
    rest = remaining(start, path)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(rest[1:], axis=0).T))])
    k = 1 + int(np.searchsorted(s, min(REJOIN_M, s[-1])))
    joint = rest[min(k, len(rest) - 1)]
    return np.vstack([densify(np.vstack([start, joint]), spacing), rest[min(k, len(rest) - 1) + 1 :]])


def ahead(start: np.ndarray, polylines_: np.ndarray, waypoints: int) -> np.ndarray:
    """Particles' waypoints (m, waypoints, 2) spread evenly by arc length along what lies ahead of `start` on each
    polyline (m, k, 2): from `start` to the polyline's point nearest to it, then on along the polyline."""
    m = len(polylines_)
    a, b = polylines_[:, :-1], polylines_[:, 1:]
    ab = b - a
    t = np.clip(np.sum((start - a) * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=2), 1e-18), 0.0, 1.0)
    nearest = a + t[..., None] * ab
    k = np.argmin(np.hypot(*(nearest - start).transpose(2, 0, 1)), axis=1)
    rows = np.arange(m)
    # Knots of each row's route: the start, the nearest point, then the polyline's vertices past it; the vertices
    # before it collapse onto the nearest point (pieces of no length), so every row has the same count.
    lengths = np.hypot(*ab.transpose(2, 0, 1))
    s = np.concatenate([np.zeros((m, 1)), np.cumsum(lengths, axis=1)], axis=1)
    s_near = s[rows, k] + t[rows, k] * lengths[rows, k]
    lead = np.hypot(*(nearest[rows, k] - start).T)
    past = np.arange(polylines_.shape[1])[None, :] > k[:, None]
    knots = np.where(past[..., None], polylines_, nearest[rows, k][:, None, :])
    knots_s = np.where(past, lead[:, None] + s - s_near[:, None], lead[:, None])
    knots = np.concatenate([np.broadcast_to(start, (m, 1, 2)), knots], axis=1)
    knots_s = np.concatenate([np.zeros((m, 1)), knots_s], axis=1)
    targets = knots_s[:, -1:] * (np.arange(1, waypoints + 1) / (waypoints + 1))[None, :]
    # Linear interpolation row by row at once: the piece each target falls in, and how far along it.
    piece = np.clip((knots_s[:, None, :] <= targets[:, :, None]).sum(axis=2) - 1, 0, knots_s.shape[1] - 2)
    s0 = np.take_along_axis(knots_s, piece, axis=1)
    s1 = np.take_along_axis(knots_s, piece + 1, axis=1)
    fraction = np.where(s1 > s0, (targets - s0) / np.where(s1 > s0, s1 - s0, 1.0), 0.0)
    p0 = np.take_along_axis(knots, piece[..., None], axis=1)
    p1 = np.take_along_axis(knots, piece[..., None] + 1, axis=1)
    return p0 + fraction[..., None] * (p1 - p0)


# Ranks classes by their nearest approach to feasibility: a metre of penetration weighs ten of length.
PENETRATION_WEIGHT = 10.0


def _archive(problem: Problem, runs: list[PSOResult], waypoints: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every position the swarms took as polylines (m, K + 2, 2), its cost, and its score: length +
    PENETRATION_WEIGHT x penetration, the penetration read back from the cost the swarm already paid for it
    (Deb's rule: worst + depth)."""
    dims = runs[0].positions.shape[-1]
    paths = polylines(problem, np.concatenate([run.positions.reshape(-1, dims) for run in runs]))
    costs = np.concatenate([run.costs.reshape(-1) for run in runs])
    lengths = np.linalg.norm(np.diff(paths, axis=1), axis=2).sum(axis=1)
    worst = worst_length(problem, waypoints)
    penetration = np.where(costs >= worst, costs - worst, 0.0)
    return paths, costs, lengths + PENETRATION_WEIGHT * penetration


# The archive's polylines are given their classes this many at a time, best first, until enough classes are seen.
SIGNATURE_CHUNK = 256


def classes_best_first(problem: Problem, paths: np.ndarray, score: np.ndarray, limit: int):
    """The homotopy classes (signatures) of the polylines (m, k, 2), each once, in the order of the best score any
    of its polylines has, at most `limit`. A class's first polyline in score order is its best, so only the
    polylines down to the limit-th class are given a signature: in a hall of 200 obstacles, a few hundred of
    the swarm's thousands."""
    order = np.argsort(score, kind="stable")
    seen: set[bytes] = set()
    for begin in range(0, len(order), SIGNATURE_CHUNK):
        rows = order[begin : begin + SIGNATURE_CHUNK]
        for signature in homotopy_signature(problem, paths[rows]):
            key = signature.tobytes()
            if key not in seen:
                seen.add(key)
                yield signature
                if len(seen) == limit:
                    return


def _best_refined(
    problem: Problem, runs: list[PSOResult], config: PlannerConfig, guided: list[np.ndarray], memo: dict
) -> np.ndarray | None:
    """The shortest valid path among the taut paths of the best homotopy classes the swarm visited, and the
    guide's valid paths `guided`.

    Every position of every iteration is an archive. Each class is scored by the best
    length + penetration any of its polylines reached (an infeasible polyline still names a class:
    which side of each obstacle it passes), and the best classes are rebuilt as taut paths. The best
    feasible polyline is also pulled taut, so a feasible swarm always yields a valid path.
    """
    paths, costs, score = _archive(problem, runs, config.waypoints)
    candidates = []
    feasible = np.flatnonzero(costs < worst_length(problem, config.waypoints))
    if len(feasible):
        taut = refine(problem, paths[feasible[np.argmin(score[feasible])]], config.spacing_m)
        if is_valid(problem, taut):
            candidates.append(taut)
    if len(problem.obstacles):
        built = 0
        # A class can be impossible (between two circles that overlap): try the next, a bounded number of times.
        for signature in classes_best_first(problem, paths, score, 3 * config.refine_candidates):
            path = class_path(problem, signature, config.spacing_m, memo=memo)
            if path is not None:  # valid: class_path checks what it builds
                candidates.append(path)
                built += 1
                if built == config.refine_candidates:
                    break
    candidates += guided
    return min(candidates, key=polyline_length) if candidates else None
