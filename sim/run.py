"""`diffbot run`: plan with PSO, simulate the closed loop, write run.rrd, summary.json and plan.png."""

import json
import math
from pathlib import Path

import mujoco
import numpy as np

from sim.camera import pinhole_model
from sim.figure import draw_plan_figure
from sim.loop import ClosedLoop, Outcome
from sim.planning import plan_scenario
from sim.recording import RunLog, close_recording, log_camera, log_plan, log_pso, log_world, open_recording, robot_shape
from sim.robot import robot_params
from sim.scenario import Scenario, ScenarioError
from sim.world import build_model

SUMMARY, RECORDING, FIGURE = "summary.json", "run.rrd", "plan.png"
# Narrowest tag cell (px) the decoder is trusted with: measured to decode every pose at 1.35 px
# (1.7 mm RMS there), against 2.7 px at the default 640 x 480 over a 4 x 3 m arena.
MIN_CELL_PX = 1.4


def run_scenario(scenario: Scenario, out_dir: str, seed: int, progress: bool = True) -> dict:
    """The whole experiment; returns the summary it wrote. Raises ScenarioError or NoPathError before writing."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # A summary left from an earlier run must not pass for this one's.
    (out / SUMMARY).unlink(missing_ok=True)
    model = build_model(scenario)
    robot = robot_params(model)
    check_tag_resolution(scenario, model, robot)
    plan = plan_scenario(scenario, seed, robot)
    rec = open_recording(str(out / RECORDING), scenario.name, seed)
    log = RunLog(
        rec,
        jpeg_quality=scenario.camera.jpeg_quality,
        raw_images=scenario.camera.raw_images,
        tag_id=scenario.robot.tag.id,
    )
    try:
        obstacles = np.array([[o.x, o.y, o.radius] for o in scenario.obstacles]).reshape(-1, 3)
        start = np.array([scenario.start.x, scenario.start.y])
        goal = np.array([scenario.goal.x, scenario.goal.y])
        log_world(rec, scenario.arena_size, obstacles, scenario.sim.obstacle_height)
        log_plan(rec, plan.path, start, goal)
        log_pso(rec, plan.cost_history, plan.swarm)
        # The camera's noise has its own stream, so it never shifts the planner's draws.
        loop = ClosedLoop(scenario, model, robot, plan, log, np.random.default_rng([seed, 1]))
        log_camera(
            rec, loop.pinhole.K, loop.pinhole.width, loop.pinhole.height, loop.pinhole.rotation, loop.pinhole.position
        )
        plate = scenario.robot.tag.plate_side_m
        robot_shape(rec, "/world/robot/true", (40, 170, 60), plate)
        robot_shape(rec, "/world/robot/estimated", (230, 120, 20), plate)
        outcome = loop.run(progress)
    finally:
        # Whatever ended the run (done, an error, Ctrl-C): send what is buffered and write the footer.
        log.close()
        close_recording(rec)
    if outcome.last_frame is not None:
        draw_plan_figure(outcome.last_frame, loop.pinhole, plan.path, outcome.driven, start, goal, out / FIGURE)
    summary = summarise(scenario, seed, plan, outcome)
    (out / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
    print(result_line(summary))
    return summary


def check_tag_resolution(scenario: Scenario, model: mujoco.MjModel, robot) -> None:
    """Refuse a camera that would see the tag's cells narrower than MIN_CELL_PX (ScenarioError, exit 2)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    pinhole = pinhole_model(model, data, scenario.camera.width, scenario.camera.height)
    cell_px = pinhole.K[0, 0] * scenario.robot.tag.cell_m / (pinhole.position[2] - robot.plate_height)
    if cell_px < MIN_CELL_PX:
        raise ScenarioError(
            f"{scenario.source}: camera: the tag's cells would be {cell_px:.2f} px wide over this arena; decoding "
            f"needs {MIN_CELL_PX} px: raise camera.width and camera.height, or robot.tag_size_m"
        )


def summarise(scenario: Scenario, seed: int, plan, outcome: Outcome) -> dict:
    """The contract's summary.json."""
    goal = scenario.goal
    final = outcome.final_pose
    errors = outcome.estimate_errors
    ct = outcome.cross_track
    timing = outcome.timing
    return {
        "scenario": scenario.name,
        "seed": seed,
        "reached_goal": outcome.reached_goal,
        "collision": outcome.collision,
        "sim_time_s": round(outcome.sim_time_s, 4),
        "wall_time_s": round(outcome.wall_time_s, 3),
        "real_time_factor": round(outcome.sim_time_s / max(outcome.wall_time_s, 1e-9), 2),
        "plan": {
            "length_m": round(plan.length, 6),
            "inflation_m": round(plan.inflation, 6),
            "plan_time_s": round(plan.plan_time_s, 4),
            "iterations": plan.iterations,
        },
        "final_error": {
            "position_m": round(math.hypot(final[0] - goal.x, final[1] - goal.y), 6),
            "heading_deg": round(abs(math.degrees((final[2] - goal.theta + math.pi) % (2 * math.pi) - math.pi)), 4),
        },
        "tracking": {
            "cross_track_rms_m": round(float(np.sqrt(np.mean(ct**2))) if len(ct) else 0.0, 6),
            "cross_track_max_m": round(float(np.abs(ct).max()) if len(ct) else 0.0, 6),
        },
        "camera": {"width": scenario.camera.width, "height": scenario.camera.height, "fps": scenario.camera.fps},
        "pose_estimate": {
            "frames": outcome.frames,
            "detected": outcome.detected,
            "position_rms_m": round(float(np.sqrt(np.mean(errors[:, 0] ** 2))) if len(errors) else math.nan, 7),
            "heading_rms_deg": round(
                math.degrees(float(np.sqrt(np.mean(errors[:, 1] ** 2)))) if len(errors) else math.nan, 5
            ),
        },
        "timing": {key: round(value, 3) for key, value in vars(timing).items()},
        "rrd": RECORDING,
    }


def result_line(summary: dict) -> str:
    """One line saying how the run ended."""
    head = "goal reached" if summary["reached_goal"] else ("COLLISION" if summary["collision"] else "TIMEOUT")
    final, tracking = summary["final_error"], summary["tracking"]
    return (
        f"{summary['scenario']}: {head} after {summary['sim_time_s']:.2f} s sim "
        f"({summary['real_time_factor']:.1f}x real time); final error {1e3 * final['position_m']:.1f} mm, "
        f"{final['heading_deg']:.2f} deg; cross-track {1e3 * tracking['cross_track_rms_m']:.1f} mm RMS"
    )
