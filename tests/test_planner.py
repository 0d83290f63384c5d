"""The PSO optimiser and planner against closed forms and the exact tangent-graph planner."""

import dataclasses

import numpy as np
import pytest

from planner import PlannerConfig
from planner.exact import exact_shortest_path
from planner.geometry import arc_points, polyline_length, segment_point_distance
from planner.guide import guide_routes
from planner.path import Arc
from planner.problem import NoPathError, make_problem
from planner.pso import PSOConfig, pso
from planner.pso_planner import homotopy_signature, plan_path
from planner.refine import class_path, is_valid

ARENA = (4.0, 3.0)


def sphere(x: np.ndarray) -> np.ndarray:
    return np.sum((x - 0.7) ** 2, axis=1)


def without_attraction(config: PSOConfig) -> PSOConfig:
    """The same swarm with beta1 = beta2 = 0 (outside the paper's range, so past the config's own check)."""
    broken = dataclasses.replace(config)
    object.__setattr__(broken, "cognitive", 0.0)
    object.__setattr__(broken, "social", 0.0)
    return broken


def test_pso_converges_on_a_sphere_function_and_its_attraction_terms_are_why():
    """Eq. 13-14 with the paper's coefficients find a 6-D sphere's minimum to 1e-6; the same swarm and draws with
    beta1 = beta2 = 0 never leave their start (v0 = 0) and stay 1e4 times worse: the update rule itself is tested."""
    config = PSOConfig(particles=30, iterations=200)
    lower, upper = np.full(6, -5.0), np.full(6, 5.0)
    initial = np.random.default_rng(3).uniform(lower, upper, (30, 6))
    result = pso(sphere, lower, upper, initial, config, np.random.default_rng(4))
    drifting = pso(sphere, lower, upper, initial, without_attraction(config), np.random.default_rng(4))
    assert result.best == pytest.approx(np.full(6, 0.7), abs=1e-3)
    assert result.best_cost < 1e-6
    assert drifting.best_cost > 1e4 * max(result.best_cost, 1e-12) and drifting.best_cost > 1e-2
    assert result.evaluations == 30 * 201


def test_pso_same_seed_same_result():
    def run(seed: int):
        rng = np.random.default_rng(seed)
        lo, hi = np.full(4, -1.0), np.full(4, 1.0)
        return pso(sphere, lo, hi, rng.uniform(lo, hi, (10, 4)), PSOConfig(particles=10, iterations=20), rng)

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.cost_history, b.cost_history)
    assert not np.array_equal(a.positions, c.positions)


def test_pso_rejects_coefficients_outside_the_papers_ranges():
    with pytest.raises(ValueError, match="inertia"):
        PSOConfig(inertia=1.2)
    with pytest.raises(ValueError, match="social"):
        PSOConfig(social=2.5)


@pytest.mark.parametrize("d,r", [(1.0, 0.3), (1.5, 0.6), (0.8, 0.75)])
def test_exact_planner_matches_closed_form_around_one_disc(d, r):
    """Start and goal at distance d either side of one grown disc of radius r: 2 sqrt(d^2 - r^2) + r (pi - 2 acos(r/d))."""
    problem = make_problem([2.0 - d, 1.5], [2.0 + d, 1.5], [[2.0, 1.5, r - 0.1]], ARENA, 0.1, 0.1)
    expected = 2 * np.sqrt(d * d - r * r) + r * (np.pi - 2 * np.arccos(r / d))
    assert exact_shortest_path(problem).length == pytest.approx(expected, rel=1e-9)


def test_exact_planner_without_obstacles_is_the_straight_line():
    problem = make_problem([0.3, 0.4], [3.5, 2.7], [], ARENA, 0.15, 0.13)
    assert exact_shortest_path(problem).length == pytest.approx(np.hypot(3.2, 2.3))


def enclosed_goal_problem():
    """The goal ringed by touching discs: no way in."""
    angles = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = np.column_stack([3.0 + 0.6 * np.cos(angles), 1.5 + 0.6 * np.sin(angles), np.full(12, 0.12)])
    return make_problem([0.5, 1.5], [3.0, 1.5], ring, ARENA, 0.15, 0.13)


def test_exact_planner_reports_an_enclosed_goal():
    with pytest.raises(NoPathError):
        exact_shortest_path(enclosed_goal_problem())


def test_pso_planner_reports_an_enclosed_goal():
    with pytest.raises(NoPathError, match="no path"):
        plan_path(enclosed_goal_problem(), PlannerConfig(), np.random.default_rng(0))


def test_exact_planner_respects_the_arena_walls():
    """A disc against the bottom wall leaves no room below it: the path must go over the top."""
    problem = make_problem([1.0, 0.5], [3.0, 0.5], [[2.0, 0.35, 0.3]], ARENA, 0.1, 0.1)
    path = exact_shortest_path(problem)
    arcs = [p for p in path.pieces if isinstance(p, Arc)]
    assert arcs and all(p.sweep < 0 for p in arcs)  # clockwise: over the top going +x


FIXED = [
    ("one_disc", [0.5, 1.5], [3.5, 1.5], [[2.0, 1.5, 0.4]]),
    ("gap", [0.4, 1.5], [3.6, 1.5], [[2.0, 0.75, 0.5], [2.0, 2.25, 0.5], [1.0, 1.6, 0.12]]),
    (
        "paper",
        [0.4, 0.4],
        [3.6, 2.6],
        [[1.3, 1.1, 0.25], [2.2, 1.6, 0.3], [2.9, 2.0, 0.2], [1.8, 2.5, 0.2], [3.0, 0.9, 0.25]],
    ),
    (
        "clutter",
        [0.3, 0.3],
        [3.7, 2.7],
        [[x, y, 0.12] for x in (1.0, 1.8, 2.6, 3.3) for y in (0.8, 1.6, 2.4)],
    ),
]


@pytest.mark.parametrize("name,start,goal,obstacles", FIXED, ids=[f[0] for f in FIXED])
def test_pso_path_is_valid_and_within_2_percent_of_exact(name, start, goal, obstacles):
    """Every segment keeps the clearance (exactly), points <= 2 cm apart, length within 2 % of the optimum."""
    problem = make_problem(start, goal, obstacles, ARENA, 0.157, 0.127)
    optimum = exact_shortest_path(problem).length
    for seed in range(3):
        plan = plan_path(problem, PlannerConfig(), np.random.default_rng(seed))
        assert is_valid(problem, plan.path)
        assert plan.path[0] == pytest.approx(start) and plan.path[-1] == pytest.approx(goal)
        assert np.linalg.norm(np.diff(plan.path, axis=0), axis=1).max() <= 0.02 + 1e-12
        assert plan.length == pytest.approx(polyline_length(plan.path))
        assert optimum <= plan.length <= 1.02 * optimum


def test_planner_same_seed_same_plan():
    problem = make_problem(*FIXED[2][1:], ARENA, 0.157, 0.127)
    a, b = (plan_path(problem, PlannerConfig(), np.random.default_rng(11)) for _ in range(2))
    assert np.array_equal(a.path, b.path) and np.array_equal(a.cost_history, b.cost_history)


def test_arc_polygon_never_cuts_inside_its_circle():
    """Sampled arcs keep every chord outside the circle, however short the arc."""
    centre = np.array([1.0, 1.0])
    for sweep in (0.01, 0.3, 2.5):
        entry = centre + 0.3 * np.array([1.0, 0.0])
        pts = arc_points(centre, 0.3, entry, sweep, 1, 0.02)
        d = segment_point_distance(pts[:-1], pts[1:], centre)
        assert d.min() >= 0.3 * (1 - 1e-12)


def test_homotopy_signature_tells_the_two_sides_of_an_obstacle_apart():
    problem = make_problem([0.5, 1.5], [3.5, 1.5], [[2.0, 1.5, 0.3]], ARENA, 0.1, 0.1)
    over = np.array([[[0.5, 1.5], [2.0, 2.2], [3.5, 1.5]]])
    under = np.array([[[0.5, 1.5], [2.0, 0.8], [3.5, 1.5]]])
    assert abs(homotopy_signature(problem, over)[0, 0]) == 1 or abs(homotopy_signature(problem, under)[0, 0]) == 1
    assert homotopy_signature(problem, over)[0, 0] != homotopy_signature(problem, under)[0, 0]


def test_homotopy_signature_counts_windings_as_the_angles_swept_do():
    """The crossing count agrees with the winding number summed from angles (an independent formula) on 2000
    random polylines round 30 obstacles, loops that wind twice included."""
    rng = np.random.default_rng(7)
    obstacles = np.column_stack([rng.uniform([0.5, 0.5], [3.5, 2.5], (30, 2)), np.full(30, 0.1)])
    problem = make_problem([0.3, 0.3], [3.7, 2.7], obstacles, ARENA, 0.1, 0.1)
    inner = rng.uniform([0.0, 0.0], [4.0, 3.0], (2000, 8, 2))
    paths = np.concatenate(
        [np.broadcast_to(problem.start_xy, (2000, 1, 2)), inner, np.broadcast_to(problem.goal_xy, (2000, 1, 2))], axis=1
    )
    loop = np.concatenate([paths, paths[:, :1]], axis=1)
    rel = loop[:, :, None, :] - obstacles[None, None, :, :2]
    angles = np.arctan2(rel[..., 1], rel[..., 0])
    swept = ((np.diff(angles, axis=1) + np.pi) % (2 * np.pi) - np.pi).sum(axis=1) / (2 * np.pi)
    signature = homotopy_signature(problem, paths)
    assert np.array_equal(signature, np.rint(swept).astype(int))
    assert np.abs(signature).max() >= 2


def test_guide_routes_run_from_start_to_goal_down_different_corridors():
    """A wall of discs with two gaps: the guide's first route takes the nearer gap, its second the other."""
    wall = [[2.0, y, 0.12] for y in np.arange(0.15, 2.9, 0.24) if not (0.6 < y < 1.0 or 2.0 < y < 2.4)]
    problem = make_problem([0.5, 1.5], [3.5, 1.5], wall, ARENA, 0.157, 0.127)
    routes = guide_routes(problem, 4)
    assert len(routes) >= 2
    for route in routes:
        assert route[0] == pytest.approx(problem.start_xy) and route[-1] == pytest.approx(problem.goal_xy)
        assert problem.inside(route).all()
    crossing = [route[np.argmin(np.abs(route[:, 0] - 2.0)), 1] for route in routes[:2]]
    assert 0.6 < crossing[0] < 1.0 or 2.0 < crossing[0] < 2.4
    assert 0.6 < crossing[1] < 1.0 or 2.0 < crossing[1] < 2.4
    assert abs(crossing[0] - crossing[1]) > 1.0


def test_guide_routes_are_empty_where_the_grid_joins_nothing():
    problem = make_problem([0.5, 1.5], [3.5, 1.5], [[2.0, 1.5, 1.6]], ARENA, 0.157, 0.127)
    assert guide_routes(problem, 4) == []
    assert guide_routes(make_problem([0.5, 1.5], [3.5, 1.5], [], ARENA, 0.157, 0.127), 0) == []


def test_class_path_with_a_memo_builds_the_same_paths():
    problem = make_problem(*FIXED[-1][1:], ARENA, 0.157, 0.127)
    rng = np.random.default_rng(2)
    inner = rng.uniform([0.3, 0.3], [3.7, 2.7], (40, 3, 2))
    paths = np.concatenate(
        [np.broadcast_to(problem.start_xy, (40, 1, 2)), inner, np.broadcast_to(problem.goal_xy, (40, 1, 2))], axis=1
    )
    memo: dict = {}
    built = 0
    for signature in homotopy_signature(problem, paths):
        alone, shared = class_path(problem, signature, 0.02), class_path(problem, signature, 0.02, memo=memo)
        assert (alone is None) == (shared is None)
        if alone is not None:
            built += 1
            assert np.array_equal(alone, shared)
    assert built >= 10


@pytest.mark.parametrize("index", [5, 11])
def test_pso_on_dense_worlds_stays_within_1_percent_of_exact(index):
    """Two of the benchmark's dense worlds (31 and 45 obstacles in 6 x 4.5 m): valid, within 1 % of the optimum;
    the first is one the swarm alone finds no way through, so the guide is what passes it."""
    from sim.experiments.random_scenarios import dense_scenarios
    from sim.loop.planning import default_robot, problem_for

    robot = default_robot()
    problem = problem_for(dense_scenarios(robot)[index], robot)
    optimum = exact_shortest_path(problem).length
    plan = plan_path(problem, PlannerConfig(), np.random.default_rng(0))
    assert is_valid(problem, plan.path)
    assert optimum <= plan.length <= 1.01 * optimum
    if index == 5:
        with pytest.raises(NoPathError):
            plan_path(problem, PlannerConfig(guide_routes=0), np.random.default_rng(0))
