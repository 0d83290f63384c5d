"""The Gymnasium face (sim/gym/): Gymnasium's own checker, the shipped controller driven through it, what it observes."""

import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim.gym  # noqa: F401  (registers diffbot/FollowPath-v0)
from sim.gym.env import OBSERVATION_SIZE
from sim.loop.experiment import run
from sim.scenario.parse import load_scenario
from sim.world.state import true_pose

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import gym_cem  # noqa: E402  (the examples, run as their users run them)
import gym_samson  # noqa: E402

SHORT = {"goal.x": 1.6, "goal.y": 1.5, "start.x": 1.0, "start.y": 1.5, "obstacles": []}


def short_env(render_mode=None, **overrides):
    """`open` cut to 0.6 m: an episode of a few seconds of sim time."""
    return gymnasium.make(
        "diffbot/FollowPath-v0", scenario="open", overrides={**SHORT, **overrides}, render_mode=render_mode
    )


def test_gymnasiums_own_checker_passes_with_warnings_as_errors():
    env = gymnasium.make("diffbot/FollowPath-v0", scenario="open", overrides=SHORT, render_mode="rgb_array")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped)
    finally:
        env.close()


def test_the_samson_controller_through_the_environment_stops_where_sim_run_stops_it():
    """paper_ideal, seed 0: the same final position as `sim.run` to 0.1 mm, the same heading to 0.01 deg."""
    info, _, _ = gym_samson.samson_through_env("paper_ideal", seed=0)
    scenario = load_scenario("paper_ideal")
    assert info["status"] == "goal reached"
    reference = run(scenario, seed=0, out=None).summary["final_error"]
    final = info["true_pose"]
    position = float(np.hypot(final[0] - scenario.goal.x, final[1] - scenario.goal.y))
    heading = abs(float(np.degrees(final[2] - scenario.goal.theta)))
    assert abs(position - reference["position_m"]) < 1e-4
    assert abs(heading - reference["heading_deg"]) < 0.01


def test_observations_are_the_estimators_not_the_truth_and_a_seed_repeats_an_episode():
    """Under camera noise and latency the observed pose is the estimate (within millimetres of the truth, never it),
    and the same seed and actions give the same observations and rewards."""
    env = short_env(**{"camera.latency_s": 0.05, "camera.noise_std": 6.0})
    try:
        runs = []
        for _ in range(2):
            observation, _ = env.reset(seed=3)
            seen = [observation]
            rewards, gaps = [], []
            for _ in range(60):
                observation, reward, terminated, truncated, info = env.step(np.array([0.2, 0.0]))  # 0.26 m/s
                seen.append(observation)
                rewards.append(reward)
                truth = info["true_pose"]
                if observation[-1]:
                    gaps.append(np.hypot(observation[0] - truth[0], observation[1] - truth[1]))
            runs.append((np.array(seen), np.array(rewards), np.array(gaps)))
    finally:
        env.close()
    (seen, rewards, gaps), (seen_again, rewards_again, _) = runs
    # 50 ms of latency: no pose reaches the estimator for the first five periods, and until one does all is 0.
    located = seen[:, -1] == 1.0
    assert seen.shape == (61, OBSERVATION_SIZE) and located[10:].all() and not located[0]
    assert not seen[~located].any()
    assert np.array_equal(seen, seen_again) and np.array_equal(rewards, rewards_again)
    assert gaps.min() > 0 and gaps.max() < 0.01
    assert rewards[10:].mean() > 0  # driving down the path is progress


def test_an_action_past_the_wheels_is_clipped_and_contact_terminates_with_the_penalty():
    """The plan goes round a disc between start and goal; the agent drives straight at it, asking for 10 m/s."""
    env = short_env(obstacles=[{"x": 1.3, "y": 1.5, "radius": 0.08}], **{"start.theta_deg": 0.0})
    try:
        env.reset(seed=0)
        low, high = env.action_space.low, env.action_space.high
        speeds = []
        for _ in range(400):
            observation, reward, terminated, truncated, info = env.step(np.array([10.0, 0.0]))  # clipped to 1
            speeds.append(observation[4])
            if terminated or truncated:
                break
        assert terminated and not truncated and info["status"] == "collision"
        assert reward < -5
        assert list(low) == [-1.0, -1.0] and list(high) == [1.0, 1.0] and 0.5 < env.unwrapped.v_max < 2.0
        # The contact's own frame is left out: the plate pitches as the robot strikes, its reading a millimetre off.
        assert max(speeds[:-1]) <= env.unwrapped.v_max * 1.05
    finally:
        env.close()


def test_the_rendered_frame_is_the_overhead_cameras_and_shows_the_robot():
    env = short_env(render_mode="rgb_array")
    try:
        env.reset(seed=0)
        pose = true_pose(env.unwrapped.sim.data, env.unwrapped.sim.ids)
        frame = env.render()
        assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8 and frame.std() > 5
        assert np.array_equal(env.render(), frame)
        assert np.array_equal(true_pose(env.unwrapped.sim.data, env.unwrapped.sim.ids), pose)  # rendering moves nothing
    finally:
        env.close()


def test_two_environments_step_side_by_side_in_processes_of_their_own():
    envs = gymnasium.make_vec(
        "diffbot/FollowPath-v0", num_envs=2, vectorization_mode="async", scenario="open", overrides=SHORT
    )
    try:
        observations, _ = envs.reset(seed=[0, 1])
        assert observations.shape == (2, OBSERVATION_SIZE)
        for _ in range(20):
            observations, rewards, terminated, truncated, _ = envs.step(np.array([[0.2, 0.0], [0.2, 0.3]]))
        assert rewards.shape == (2,) and not terminated.any()
        assert not np.allclose(observations[0], observations[1])
    finally:
        envs.close()


def test_without_gymnasium_the_face_says_how_to_install_it(tmp_path):
    shadow = tmp_path / "gymnasium"
    shadow.mkdir()
    (shadow / "__init__.py").write_text("raise ImportError('No module named gymnasium (shadowed by the test)')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    done = subprocess.run([sys.executable, "-c", "import sim.gym"], capture_output=True, text=True, env=env)
    assert done.returncode == 1 and "pip install -e '.[gym]'" in done.stderr.strip().splitlines()[-1]


def test_the_cross_entropy_example_raises_its_return():
    """scripts/gym_cem.py, three small generations on a short world: the elite return rises."""
    env = short_env()
    try:
        history = gym_cem.cem(env, generations=3, population=6, elite=2, steps=80, seed=0)
    finally:
        env.close()
    elite = [mean for _, mean in history]
    assert elite[-1] > elite[0]


def test_an_agent_that_never_moves_is_truncated_at_the_runs_timeout():
    env = short_env(**{"sim.timeout_base_s": 1.0, "sim.timeout_per_m_s": 0.0})
    try:
        env.reset(seed=0)
        steps, terminated, truncated = 0, False, False
        while not (terminated or truncated) and steps < 1000:
            _, _, terminated, truncated, info = env.step(np.zeros(2))
            steps += 1
        assert truncated and not terminated and info["status"] == "timeout"
        timeout = env.unwrapped.sim.timeout  # the scenario's budget, grown for the path at cruise speed
        assert steps == pytest.approx(timeout / env.unwrapped.dt, abs=2) and info["t"] > timeout
    finally:
        env.close()
