"""The shipped Samson controller driven through the Gymnasium face, beside `sim.run` on the same scenario and seed;
and the environment's speed, one environment and N side by side in processes (`--vector N`).

    .venv/bin/python scripts/gym_samson.py --scenario paper_ideal --seed 0 --vector 2
"""

import argparse
import time

import gymnasium
import numpy as np

import sim
import sim.gym  # noqa: F401  (registers diffbot/FollowPath-v0)
from sim.control.samson import PathController
from sim.loop.experiment import run


def samson_through_env(scenario: str, seed: int) -> tuple[dict, int, float]:
    """(last info, steps, seconds) of one episode with Samson as the policy, reading the estimate back."""
    env = gymnasium.make("diffbot/FollowPath-v0", scenario=scenario)
    try:
        observation, info = env.reset(seed=seed)
        s = env.unwrapped.scenario
        controller = PathController(s.controller)
        controller.reset(env.unwrapped.sim.plan.path.copy(), np.array([s.goal.x, s.goal.y, s.goal.theta]))
        steps, started = 0, time.perf_counter()
        while True:
            estimate = np.array([observation[0], observation[1], np.arctan2(observation[3], observation[2])])
            action = env.unwrapped.action(*controller.step(estimate, info["t"]))
            observation, _, terminated, truncated, info = env.step(action)
            steps += 1
            if terminated or truncated:
                return info, steps, time.perf_counter() - started
    finally:
        env.close()


def vector_speed(scenario: str, count: int, steps: int) -> float:
    """Steps per second of each of `count` environments stepped together, async (a process each)."""
    envs = gymnasium.make_vec("diffbot/FollowPath-v0", num_envs=count, vectorization_mode="async", scenario=scenario)
    try:
        envs.reset(seed=list(range(count)))
        action = np.tile([0.3, 0.0], (count, 1))
        started = time.perf_counter()
        for _ in range(steps):
            envs.step(action)
        return steps / (time.perf_counter() - started)
    finally:
        envs.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper_ideal")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--vector", type=int, default=0, help="also time N environments side by side")
    parser.add_argument("--steps", type=int, default=500, help="steps of the side-by-side timing")
    args = parser.parse_args()
    info, steps, seconds = samson_through_env(args.scenario, args.seed)
    final = info["true_pose"]
    reference = run(sim.load_scenario(args.scenario), seed=args.seed, out=None).summary
    goal = sim.load_scenario(args.scenario).goal
    error_mm = 1e3 * float(np.hypot(final[0] - goal.x, final[1] - goal.y))
    print(f"through the environment: {info['status']} after {info['t']:.2f} s sim, final error {error_mm:.4f} mm")
    print(f"  {steps} steps in {seconds:.2f} s: {steps / seconds:.0f} steps/s")
    print(f"sim.run: {reference['status']}, final error {reference['final_error']['position_m'] * 1e3:.4f} mm")
    if args.vector:
        print(
            f"{args.vector} environments async: {vector_speed(args.scenario, args.vector, args.steps):.0f} steps/s each"
        )


if __name__ == "__main__":
    main()
