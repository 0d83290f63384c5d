"""Bare physics' real-time factor: the yardstick every loop figure is divided by."""

import math
import time

import mujoco
import numpy as np

from sim.scenario.model import robot_prefix
from sim.world.build import build_model
from sim.world.robot import resolve_ids

BARE_REPEATS = 3  # best of: a shared machine's hiccups only ever slow a repeat down


def bare_physics_rtf(scenario, voltages: np.ndarray | list[np.ndarray], replay: bool = True) -> float:
    """Real-time factor of mj_step alone on the scenario's model from its start, one step per row of voltages
    (steps, 2): the run's own (left, right) motor voltages replayed, so the physics does the run's work (the robot
    driving, its contacts rolling), or with `replay` false the motors left at 0 V (the robot at rest). A fleet's:
    each robot's voltages (steps, 2), in the fleet's order, a list."""
    model = build_model(scenario.world)
    each = voltages if isinstance(voltages, list) else [voltages]
    prefixes = [robot_prefix(i, r.name) for i, r in enumerate(scenario.robots)] or [""]
    motors = np.array([resolve_ids(model, prefix).motors for prefix in prefixes]).reshape(-1)
    steps = min(len(v) for v in each)
    table = np.hstack([v[:steps] for v in each]) if replay else np.zeros((steps, len(motors)))
    best = math.inf
    for _ in range(BARE_REPEATS):
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        ctrl = data.ctrl
        started = time.perf_counter()
        if len(motors) == 2:
            (m0, m1) = motors.tolist()
            for left, right in table.tolist():
                ctrl[m0], ctrl[m1] = left, right
                mujoco.mj_step(model, data)
        else:
            for row in table:
                ctrl[motors] = row
                mujoco.mj_step(model, data)
        best = min(best, time.perf_counter() - started)
    return steps * model.opt.timestep / best
