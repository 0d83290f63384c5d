"""Particle swarm optimisation, the paper's eq. 13-14, on batches: cost (n_particles, D) -> (n_particles,)."""

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from planner.bounds import bounded, check_bounds

Cost = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, kw_only=True)
class PSOConfig:
    """Swarm size, iterations, and eq. 14's alpha (inertia, in (0, 1)), beta1 (cognitive), beta2 (social) in [1, 2].

    velocity_limit caps each velocity component as a fraction of that dimension's range.
    topology: "global" attracts every particle to the swarm's best (eq. 14 as printed); "ring" to the
    best of its `neighbours` on either side; "clusters" to the best of its own group of `neighbours`
    consecutive particles, groups never talking to each other (niching: each group can settle in a
    different basin, here a different homotopy class).
    """

    particles: int = bounded(40, 2, 2000, "a swarm needs two; 2000 already costs seconds an iteration")
    iterations: int = bounded(100, 1, 5000, "past a few thousand a swarm has long converged")
    inertia: float = bounded(0.72, 0.0, 1.0, "the paper's alpha; 1 or more diverges", open_lo=True, open_hi=True)
    cognitive: float = bounded(1.49, 1.0, 2.0, "the paper's beta1")
    social: float = bounded(1.49, 1.0, 2.0, "the paper's beta2")
    velocity_limit: float = bounded(0.2, 0.0, 1.0, "a fraction of each dimension's range", open_lo=True)
    topology: Literal["global", "ring", "clusters"] = "global"
    neighbours: int = bounded(2, 1, 2000, "particles on each side (ring) or per group (clusters)")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True)
class PSOResult:
    best: np.ndarray  # (D,) gbest position
    best_cost: float
    personal_best: np.ndarray  # (n, D)
    personal_cost: np.ndarray  # (n,)
    cost_history: np.ndarray  # (iterations + 1,) gbest cost after initialisation and after each iteration
    positions: np.ndarray  # (iterations + 1, n, D) the swarm at each iteration
    costs: np.ndarray  # (iterations + 1, n) the cost of each of those positions
    evaluations: int


def pso(
    cost: Cost,
    lower: np.ndarray,
    upper: np.ndarray,
    initial: np.ndarray,
    config: PSOConfig,
    rng: np.random.Generator,
    deadline: float | None = None,
) -> PSOResult:
    """Minimise cost within [lower, upper] from the initial swarm (n, D); eq. 13-14 with v^0 = 0.

    deadline: a time.perf_counter() instant after which no further iteration starts (anytime: the best so far)."""
    x = np.clip(np.array(initial, dtype=float), lower, upper)
    n, dims = x.shape
    v = np.zeros_like(x)
    v_max = config.velocity_limit * (upper - lower)
    f = cost(x)
    pbest, pbest_cost = x.copy(), f.copy()
    g = int(np.argmin(f))
    history, positions, costs = [pbest_cost[g]], [x.copy()], [f.copy()]
    neighbourhood = _neighbourhoods(n, config)
    done = 0
    for _ in range(config.iterations):
        if deadline is not None and time.perf_counter() >= deadline:
            break
        done += 1
        if neighbourhood is None:
            leader = pbest[g]
        else:
            leader = pbest[neighbourhood[np.arange(n), np.argmin(pbest_cost[neighbourhood], axis=1)]]
        r1, r2 = rng.random((n, dims)), rng.random((n, dims))
        v = config.inertia * v + config.cognitive * r1 * (pbest - x) + config.social * r2 * (leader - x)
        v = np.clip(v, -v_max, v_max)
        x = x + v
        # A particle that hits a bound stops there in that dimension.
        outside = (x < lower) | (x > upper)
        x = np.clip(x, lower, upper)
        v[outside] = 0.0
        f = cost(x)
        improved = f < pbest_cost
        pbest[improved], pbest_cost[improved] = x[improved], f[improved]
        g = int(np.argmin(pbest_cost))
        history.append(pbest_cost[g])
        positions.append(x.copy())
        costs.append(f)
    return PSOResult(
        best=pbest[g].copy(),
        best_cost=float(pbest_cost[g]),
        personal_best=pbest,
        personal_cost=pbest_cost,
        cost_history=np.array(history),
        positions=np.array(positions),
        costs=np.array(costs),
        evaluations=n * (done + 1),
    )


def _neighbourhoods(n: int, config: PSOConfig) -> np.ndarray | None:
    """(n, k) indices of each particle's neighbourhood, itself included; None for the global topology."""
    if config.topology == "ring":
        return (np.arange(n)[:, None] + np.arange(-config.neighbours, config.neighbours + 1)[None, :]) % n
    if config.topology == "clusters":
        size = config.neighbours
        groups = np.arange(n) // size
        members = groups[:, None] * size + np.arange(size)[None, :]
        # A last, smaller group repeats its own members rather than borrowing from another group.
        return np.where(members < n, members, np.arange(n)[:, None])
    return None
