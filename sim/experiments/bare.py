"""Bare physics' real-time factor: the yardstick every loop figure is divided by."""

import math
import time

import mujoco
import numpy as np

from sim.world.build import build_model
from sim.world.robot import resolve_ids

BARE_REPEATS = 3  # best of: a shared machine's hiccups only ever slow a repeat down


def bare_physics_rtf(scenario, voltages: np.ndarray, replay: bool = True) -> float:
    """Real-time factor of mj_step alone on the scenario's model from its start, one step per row of voltages
    (steps, 2): the run's own (left, right) motor voltages replayed, so the physics does the run's work (the robot
    driving, its contacts rolling), or with `replay` false the motors left at 0 V (the robot at rest)."""
    model = build_model(scenario.world)
    motors = resolve_ids(model).motors
    rows = voltages.tolist() if replay else [(0.0, 0.0)] * len(voltages)
    best = math.inf
    for _ in range(BARE_REPEATS):
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        started = time.perf_counter()
        for left, right in rows:
            data.ctrl[motors[0]], data.ctrl[motors[1]] = left, right
            mujoco.mj_step(model, data)
        best = min(best, time.perf_counter() - started)
    return len(rows) * model.opt.timestep / best
