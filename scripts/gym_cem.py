"""A policy learned through the Gymnasium face: the cross-entropy method on a linear policy, numpy alone.

The policy reads three things from the observation (the path point 0.3 m ahead and the goal, both in the robot's
frame, and a constant) and answers (v, omega) as a linear map of them: ten numbers. Each generation draws a
population of policies from a Gaussian, runs each for one episode from the same seed (cut at --steps control
periods), keeps the best few and refits the Gaussian to them. It prints each generation's best and mean return:
the return rises as the policy learns to drive down the path. Actions are fractions of the robot's limits.

    .venv/bin/python scripts/gym_cem.py --generations 6 --population 12
"""

import argparse

import gymnasium
import numpy as np

import sim.gym  # noqa: F401  (registers diffbot/FollowPath-v0)
from sim.gym.env import PATH_POINTS

# Observation indices: the path point 0.3 m ahead (dx, dy), the goal (dx, dy).
AHEAD = 10 + 2 * 2
FEATURES = (AHEAD, AHEAD + 1, 6, 7)


def features(observation: np.ndarray) -> np.ndarray:
    return np.append(observation[list(FEATURES)], 1.0)


def episode(env, weights: np.ndarray, steps: int, seed: int) -> float:
    """The return of one episode of the linear policy `weights` (2, features)."""
    observation, _ = env.reset(seed=seed)
    total = 0.0
    for _ in range(steps):
        observation, reward, terminated, truncated, _ = env.step(weights @ features(observation))
        total += reward
        if terminated or truncated:
            break
    return total


# The first generation's spread round the zero policy (m/s and rad/s per metre of feature).
INITIAL_STD = 0.3


def cem(env, generations: int, population: int, elite: int, steps: int, seed: int) -> list[tuple[float, float]]:
    """(best, elite mean) return of each generation."""
    rng = np.random.default_rng(seed)
    size = (2, len(FEATURES) + 1)
    mean, std = np.zeros(size), np.full(size, INITIAL_STD)
    history = []
    for generation in range(generations):
        candidates = mean + std * rng.standard_normal((population, *size))
        returns = np.array([episode(env, w, steps, seed) for w in candidates])
        chosen = np.argsort(returns)[-elite:]
        mean, std = candidates[chosen].mean(axis=0), candidates[chosen].std(axis=0) + 0.02
        history.append((float(returns.max()), float(returns[chosen].mean())))
        print(f"generation {generation}: best return {returns.max():.3f}, elite mean {returns[chosen].mean():.3f}")
    return history


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper_ideal")
    parser.add_argument("--generations", type=int, default=6)
    parser.add_argument("--population", type=int, default=12)
    parser.add_argument("--elite", type=int, default=3)
    parser.add_argument("--steps", type=int, default=300, help="control periods per episode")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    assert PATH_POINTS >= 3
    env = gymnasium.make("diffbot/FollowPath-v0", scenario=args.scenario)
    try:
        cem(env, args.generations, args.population, args.elite, args.steps, args.seed)
    finally:
        env.close()


if __name__ == "__main__":
    main()
