"""diffbot/FollowPath-v0: one run of a scenario as a Gymnasium episode, the agent in the controller's seat.

reset(seed) plans the scenario's path from that seed (as `sim.run(scenario, seed=seed)` does) and puts the robot on its
start; each step is one control period (`controller.rate_hz`): the action (v, omega) becomes the wheels'
setpoints as any controller's command does, and physics, the camera, the decoder and the estimator run to the
next period. Actions are in [-1, 1] (as Gymnasium asks of a Box): fractions of the robot's limits, v_max the
wheels' no-load speed on the tyres (`FollowPathEnv.v_max`, m/s) and omega_max = v_max / half-track (rad/s);
`command(action)` and `action(v, omega)` convert.

Observations are what a controller in the loop is given, never the truth: the estimator's pose (the camera
chain's, dead-reckoned between frames), the velocity it implies over the last period, the goal and the next
stretch of the path in force in the robot's frame, and whether a pose has been decoded yet (before the first
decoded frame everything else is 0). float64, so a policy that reads the pose back gets the estimate exactly.

Reward: the progress of the true pose along the plan (m), less CROSS_TRACK_WEIGHT x |cross-track| (m) x dt and
EFFORT_WEIGHT x (v^2 + (half-track x omega)^2) x dt, plus GOAL_BONUS when the robot has stopped within the
goal's tolerance, less CONTACT_PENALTY on contact. Terminated at the goal or on contact; truncated at the run's
timeout (its status says which: "timeout" or "never decoded"). `info` has the truth and the run's figures so far.
"""

import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from planner.geometry import wrap_angle
from sim.control.path import path_errors, path_geometry
from sim.loop.simulation import Progress, Simulation
from sim.scenario.parse import load_scenario

ENV_ID = "diffbot/FollowPath-v0"
# The path ahead in the observation: this many points, this far apart along it (m).
PATH_POINTS, PATH_STEP_M = 10, 0.1
CROSS_TRACK_WEIGHT, EFFORT_WEIGHT = 1.0, 0.01
GOAL_BONUS, CONTACT_PENALTY = 10.0, 10.0
# Observation layout: x, y, cos theta, sin theta, v, omega, goal (dx, dy, cos, sin) in the robot's frame,
# the path's points (dx, dy) in the robot's frame, located (0 or 1).
OBSERVATION_SIZE = 10 + 2 * PATH_POINTS + 1


# Observed speeds are bounded at this many times the robot's limits (an estimate that jumps on a late frame).
SPEED_BOUND = 20.0


def observation_space(arena: tuple[float, float], v_max: float, omega_max: float) -> spaces.Box:
    """Bounds of the observation: positions within the arena's span either way, unit vectors, speeds within
    SPEED_BOUND of the limits; an observation is clipped to them."""
    span = 2.0 * float(np.hypot(*arena))
    high = np.full(OBSERVATION_SIZE, span)  # positions, the goal and the path's points
    high[2:4] = high[8:10] = high[-1] = 1.0  # unit vectors, and the located flag
    high[4], high[5] = SPEED_BOUND * v_max, SPEED_BOUND * omega_max
    low = -high
    low[-1] = 0.0
    return spaces.Box(low, high, dtype=np.float64)


class _Commanded:
    """The controller the loop steps: it answers with the action the environment was last given."""

    done = False

    def __init__(self) -> None:
        self.command = (0.0, 0.0)

    def reset(self, path: np.ndarray, goal: np.ndarray) -> None:
        self.command = (0.0, 0.0)

    def step(self, estimate: np.ndarray, t: float) -> tuple[float, float]:
        return self.command


class FollowPathEnv(gymnasium.Env):
    """The testbed with the agent as its controller; `scenario` a shipped name or a path, `overrides` dotted
    scenario keys over the file's (as `--set` takes them: {"camera.latency_s": 0.1})."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self, scenario: str | Path = "paper", overrides: dict[str, Any] | None = None, render_mode: str | None = None
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: the environment renders only 'rgb_array'")
        self.render_mode = render_mode
        self.scenario = load_scenario(str(scenario), overrides)
        self._controller = _Commanded()
        self.sim = Simulation(self.scenario, controller=self._controller, inline_capture=True)
        robot = self.sim.robot
        self.v_max = self.sim.max_wheel_speed * robot.wheel_radius
        self.omega_max = self.v_max / robot.half_track
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
        self.observation_space = observation_space(self.scenario.arena_size, self.v_max, self.omega_max)
        self.dt = self.sim.control_every * self.sim.timestep
        self._last: tuple[float, np.ndarray] | None = None  # (time, estimate) of the last observation
        # The reward scores the truth against the plan; the observation reads the path in force from the estimate.
        self._plan = self._truth_hint = self._progress = None
        self._in_force, self._estimate_hint = None, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        run_seed = seed if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.sim.reset(run_seed)
        self._plan, self._truth_hint, self._progress = path_geometry(self.sim.plan.path), 0, 0.0
        self._last, self._in_force, self._estimate_hint = None, None, 0
        return self._observation(), self._info()

    def step(self, action):
        v, omega = self.command(action)
        self._controller.command = (v, omega)
        self.sim.step()
        status = self.sim.conclude()
        observation = self._observation()
        progress = self.sim.progress()
        truth = progress.true_pose
        self._truth_hint, s, e_y, _, _ = path_errors(self._plan, truth, self._truth_hint)
        reward = s - self._progress
        self._progress = s
        half = self.sim.robot.half_track
        reward -= CROSS_TRACK_WEIGHT * abs(e_y) * self.dt + EFFORT_WEIGHT * (v * v + (half * omega) ** 2) * self.dt
        terminated = status in ("goal reached", "collision")
        if status == "goal reached":
            reward += GOAL_BONUS
        elif status == "collision":
            reward -= CONTACT_PENALTY
        truncated = status is not None and not terminated
        return observation, float(reward), terminated, truncated, self._info(progress)

    def command(self, action) -> tuple[float, float]:
        """(v m/s, omega rad/s) of an action: each in [-1, 1], a fraction of the robot's limit (clipped there)."""
        a = np.clip(np.asarray(action, dtype=float).reshape(2), -1.0, 1.0)
        return float(a[0]) * self.v_max, float(a[1]) * self.omega_max

    def action(self, v: float, omega: float) -> np.ndarray:
        """The action that commands (v m/s, omega rad/s): what a controller's command is in this action space."""
        return np.array([v / self.v_max, omega / self.omega_max])

    def render(self) -> np.ndarray | None:
        """The overhead camera's full frame (height, width, 3) uint8 now, as the camera renders it."""
        if self.render_mode != "rgb_array":
            return None
        return self.sim.camera.render(self.sim.data)

    def close(self) -> None:
        self.sim.close()

    def _observation(self) -> np.ndarray:
        estimate = self.sim.observe()
        out = np.zeros(OBSERVATION_SIZE)
        if estimate is None:
            return out
        t = float(self.sim.data.time)
        x, y, theta = (float(v) for v in estimate)
        v = omega = 0.0
        if self._last is not None and t > self._last[0]:
            span, before = t - self._last[0], self._last[1]
            v = ((x - before[0]) * math.cos(theta) + (y - before[1]) * math.sin(theta)) / span
            omega = float(wrap_angle(theta - before[2])) / span
        self._last = (t, np.array(estimate, dtype=float))
        goal = self.scenario.goal
        c, s = math.cos(theta), math.sin(theta)

        def body(px: np.ndarray, py: np.ndarray) -> np.ndarray:  # world points into the robot's frame
            dx, dy = px - x, py - y
            return np.column_stack([c * dx + s * dy, -s * dx + c * dy])

        geometry = self._path_in_force()
        self._estimate_hint, s_here, *_ = path_errors(geometry, np.array([x, y, theta]), self._estimate_hint)
        ahead = np.clip(s_here + PATH_STEP_M * np.arange(1, PATH_POINTS + 1), 0.0, geometry.length)
        points = np.column_stack([np.interp(ahead, geometry.s, geometry.points[:, k]) for k in range(2)])
        heading = float(wrap_angle(goal.theta - theta))
        out[:6] = x, y, c, s, v, omega
        out[6:8] = body(np.array([goal.x]), np.array([goal.y]))[0]
        out[8:10] = math.cos(heading), math.sin(heading)
        out[10 : 10 + 2 * PATH_POINTS] = body(points[:, 0], points[:, 1]).reshape(-1)
        out[-1] = 1.0
        return np.clip(out, self.observation_space.low, self.observation_space.high)

    def _path_in_force(self):
        """The geometry of the path in force (the plan's, then each replan's)."""
        if self._in_force is None or self._in_force[0] is not self.sim.path:
            self._in_force, self._estimate_hint = (self.sim.path, path_geometry(self.sim.path)), 0
        return self._in_force[1]

    def _info(self, p: Progress | None = None) -> dict[str, Any]:
        p = self.sim.progress() if p is None else p
        return {
            "true_pose": p.true_pose,
            "t": p.t,
            "status": p.status,
            "plan_length_m": p.plan_length_m,
            "frames": p.frames,
            "detected": p.detected,
            "cross_track_rms_m": p.cross_track_rms_m,
            "min_clearance_m": p.min_clearance_m,
        }
