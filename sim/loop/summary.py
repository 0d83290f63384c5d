"""summary.json (contract) from a run's plan and outcome, strict JSON: a figure that could not be measured is null."""

import math

import numpy as np

from planner.geometry import wrap_angle
from planner.pso_planner import Plan
from sim.loop.outcome import Outcome
from sim.scenario.model import Scenario


def rms(values: np.ndarray) -> float | None:
    """Root mean square, or None for no values."""
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else None


def rounded(value: float | None, digits: int) -> float | None:
    """value rounded, None (JSON null) for a missing or non-finite one."""
    return None if value is None or not math.isfinite(value) else round(float(value), digits)


def summarise(scenario: Scenario, seed: int, plan: Plan, outcome: Outcome, rrd: str | None) -> dict:
    """The contract's summary.json for one run."""
    goal, final, errors, ct = scenario.goal, outcome.final_pose, outcome.estimate_errors, outcome.cross_track
    fused = fused_errors(outcome)
    heading_rms = rms(errors[:, 1])
    fused_heading_rms = rms(fused[:, 1])
    return {
        **_verdict(scenario, seed, outcome),
        **_times(outcome),
        "plan": {
            "planner": outcome.planner,
            "length_m": round(plan.length, 6),
            "inflation_m": round(plan.inflation, 6),
            "plan_time_s": round(plan.plan_time_s, 4),
            "iterations": plan.iterations,
        },
        "controller": outcome.controller if outcome.control is None else "external",
        "final_error": {
            "position_m": round(math.hypot(final[0] - goal.x, final[1] - goal.y), 6),
            "heading_deg": round(abs(math.degrees(wrap_angle(final[2] - goal.theta))), 4),
            "tolerance_m": scenario.goal_tolerance_m,
            "tolerance_deg": scenario.goal_tolerance_deg,
        },
        "tracking": {
            "cross_track_rms_m": rounded(rms(ct), 6),
            "cross_track_max_m": rounded(float(np.abs(ct).max()) if len(ct) else None, 6),
        },
        "camera": camera_settings(scenario),
        "calibration": {
            "source": outcome.calibration["source"],
            "reprojection_rms_px": rounded(outcome.calibration["reprojection_rms_px"], 4),
        },
        **({} if outcome.control is None else {"control": outcome.control}),
        "estimator": scenario.estimator.kind,
        "pose_estimate": {
            "frames": outcome.frames,
            "detected": outcome.detected,
            "windows": outcome.windows,
            "position_rms_m": rounded(rms(errors[:, 0]), 7),
            "heading_rms_deg": rounded(None if heading_rms is None else math.degrees(heading_rms), 5),
            "fused_position_rms_m": rounded(rms(fused[:, 0]), 7),
            "fused_heading_rms_deg": rounded(None if fused_heading_rms is None else math.degrees(fused_heading_rms), 5),
        },
        "replans": outcome.replans,
        "replan_time_s": None
        if not len(outcome.replan_times)
        else {
            "median": round(float(np.median(outcome.replan_times)), 5),
            "max": round(float(outcome.replan_times.max()), 5),
        },
        "safety_stops": outcome.safety_stops,
        "min_clearance_m": rounded(outcome.min_clearance, 6),
        "max_tilt_deg": round(outcome.max_tilt_deg, 3),
        "timing": _timing(outcome),
        "ros2": outcome.ros2,
        "rrd": rrd,
    }


def _verdict(scenario: Scenario, seed: int, outcome) -> dict:
    """What every summary opens with, a robot alone's or a fleet's: the run, how it ended, and why where a robot's
    controller or planner failed or a hold timed out (`failure`)."""
    failure = getattr(outcome, "failure", None)  # a fleet's robots each say their own
    return {
        "scenario": scenario.name,
        "seed": seed,
        "status": outcome.status,
        **({} if failure is None else {"failure": failure}),
        "reached_goal": outcome.reached_goal,
        "collision": outcome.collision,
    }


def _times(outcome) -> dict:
    """The run's sim time and wall time (s), and their ratio."""
    wall = outcome.wall_time_s
    return {
        "sim_time_s": round(outcome.sim_time_s, 4),
        "wall_time_s": round(wall, 3),
        "real_time_factor": rounded(outcome.sim_time_s / wall if wall > 0 else None, 2),
    }


def _timing(outcome) -> dict:
    """The loop's wall time by stage (s)."""
    return {key: round(value, 3) for key, value in vars(outcome.timing).items()}


# What a fleet's summary keeps at its top, not in each robot's object.
FLEET_WIDE = ("scenario", "seed", "camera", "calibration", "rrd", "wall_time_s", "real_time_factor")


def summarise_fleet(
    scenario: Scenario, seed: int, plans: dict, outcome, rrd: str | None, lanes: list[Scenario] | None = None
) -> dict:
    """The contract's summary.json for a fleet's run (sim/loop/outcome.py's FleetOutcome): the fleet's verdict, the
    smallest gap between two robots, the makespan, and each robot's summary as one robot's run has it (lanes: each
    robot's scenario as its run ended, with the goal it was last given; default the fleet's own)."""
    robots, calibration = [], None
    for i, r in enumerate(scenario.robots):
        own_scenario = scenario.lane(i) if lanes is None else lanes[i]
        own = summarise(own_scenario, seed, plans[r.name], outcome.robots[r.name], rrd=None)
        calibration = calibration or own["calibration"]
        robots.append({"name": r.name, "tag_id": r.tag_id, **{k: v for k, v in own.items() if k not in FLEET_WIDE}})
    return {
        **_verdict(scenario, seed, outcome),
        "coordination": scenario.fleet.coordination,
        "min_separation_m": rounded(outcome.min_separation, 6),
        "makespan_s": rounded(outcome.makespan_s, 4),
        **_times(outcome),
        "camera": camera_settings(scenario),
        "calibration": calibration,  # the camera's: the same in every robot's own
        "timing": _timing(outcome),
        "ros2": outcome.ros2,
        "robots": robots,
        "rrd": rrd,
    }


def figures(summary: dict) -> dict:
    """The figures runs are compared by, flat, from a summary.json: results.csv's columns, [expect]'s quantities
    and the benchmarks' rows all read them here. A fleet's are its robots' at their worst (the largest error, the
    smallest share decoded), beside its own (min_separation_m, makespan_s)."""
    if "robots" in summary:
        return fleet_figures(summary)
    pose, final = summary["pose_estimate"], summary["final_error"]
    return {
        "reached_goal": summary["reached_goal"],
        "collision": summary["collision"],
        "final_position_m": final["position_m"],
        "final_heading_deg": final["heading_deg"],
        "cross_track_rms_m": summary["tracking"]["cross_track_rms_m"],
        "cross_track_max_m": summary["tracking"]["cross_track_max_m"],
        "plan_length_m": summary["plan"]["length_m"],
        "fused_position_rms_m": pose["fused_position_rms_m"],
        "detected": pose["detected"],
        "frames": pose["frames"],
        "detected_fraction": pose["detected"] / pose["frames"] if pose["frames"] else None,
        "sim_time_s": summary["sim_time_s"],
        "real_time_factor": summary["real_time_factor"],
        "min_clearance_m": summary["min_clearance_m"],
        "max_tilt_deg": summary["max_tilt_deg"],
        "replans": summary["replans"],
        "safety_stops": summary["safety_stops"],
        "min_separation_m": None,  # a fleet's: no other robot to keep from
        "makespan_s": None,
    }


def fleet_figures(summary: dict) -> dict:
    """figures() of a fleet's summary: each figure at its worst over the robots (None where no robot measured it)."""
    each = [figures({**robot, "real_time_factor": None}) for robot in summary["robots"]]

    def worst(key: str, pick=max):
        values = [f[key] for f in each if f[key] is not None]
        return pick(values) if values else None

    return {
        "reached_goal": summary["reached_goal"],
        "collision": summary["collision"],
        "final_position_m": worst("final_position_m"),
        "final_heading_deg": worst("final_heading_deg"),
        "cross_track_rms_m": worst("cross_track_rms_m"),
        "cross_track_max_m": worst("cross_track_max_m"),
        "plan_length_m": sum(f["plan_length_m"] for f in each),
        "fused_position_rms_m": worst("fused_position_rms_m"),
        "detected": sum(f["detected"] for f in each),
        "frames": sum(f["frames"] for f in each),
        "detected_fraction": worst("detected_fraction", min),
        "sim_time_s": summary["sim_time_s"],
        "real_time_factor": summary["real_time_factor"],
        "min_clearance_m": worst("min_clearance_m", min),
        "max_tilt_deg": worst("max_tilt_deg"),
        "replans": sum(f["replans"] for f in each),
        "safety_stops": sum(f["safety_stops"] for f in each),
        "min_separation_m": summary["min_separation_m"],
        "makespan_s": summary["makespan_s"],
    }


def camera_settings(scenario: Scenario) -> dict:
    """The overhead camera the run used, its realism settings included, and the odometry's."""
    c, o = scenario.camera, scenario.odometry
    return {
        "width": c.width,
        "height": c.height,
        "fps": c.fps,
        "noise_std": c.noise_std,
        "latency_s": c.latency_s,
        "dropout": c.dropout,
        "dropout_burst_frames": c.dropout_burst_frames,
        "occlusion_start_s": c.occlusion_start_s,
        "occlusion_s": c.occlusion_s,
        "exposure_s": c.exposure_s,
        "defocus_px": c.defocus_px,
        "vignetting": c.vignetting,
        "stream_jpeg_quality": c.stream_jpeg_quality,
        "distortion": list(c.distortion),
        "calibration": c.calibration,
        "odometry": {
            "encoder_cpr": o.encoder_cpr,
            "wheel_radius_error": o.wheel_radius_error,
            "half_track_error": o.half_track_error,
        },
    }


def fused_errors(outcome: Outcome) -> np.ndarray:
    """(n, 2) position (m) and heading (rad) error of the controller's estimate at each control step it had one."""
    known = np.isfinite(outcome.estimates).all(axis=1)
    estimates, truth = outcome.estimates[known], outcome.true_poses[known]
    position = np.hypot(*(estimates[:, :2] - truth[:, :2]).T)
    return np.column_stack([position, wrap_angle(estimates[:, 2] - truth[:, 2])]).reshape(-1, 2)


def result_line(summary: dict) -> str:
    """One line saying how the run ended, with its figures."""
    if "robots" in summary:
        separation, makespan = summary["min_separation_m"], summary["makespan_s"]
        done = sum(robot["reached_goal"] for robot in summary["robots"])
        return (
            f"{summary['scenario']}: {summary['status']} ({done} of {len(summary['robots'])} robots on their goals) after "
            f"{summary['sim_time_s']:.2f} s sim ({summary['real_time_factor'] or 0:.1f}x real time); makespan "
            + ("-" if makespan is None else f"{makespan:.2f} s")
            + ("" if separation is None else f"; closest two robots {1e3 * separation:.0f} mm apart")
        )
    final, tracking = summary["final_error"], summary["tracking"]
    cross_track = tracking["cross_track_rms_m"]
    return (
        f"{summary['scenario']}: {summary['status']} after {summary['sim_time_s']:.2f} s sim "
        f"({summary['real_time_factor'] or 0:.1f}x real time); final error {1e3 * final['position_m']:.1f} mm, "
        f"{final['heading_deg']:.2f} deg; cross-track "
        + ("-" if cross_track is None else f"{1e3 * cross_track:.1f} mm RMS")
    )


def failure_line(summary: dict) -> str:
    """Why a run that did not reach its goal failed, in words (the CLI's last stderr line on exit 1)."""
    if "robots" in summary:
        return "; ".join(
            f"robots[{i}] ({robot['name']!r}): {failure_line({**robot, 'scenario': summary['scenario']})}"
            for i, robot in enumerate(summary["robots"])
            if not robot["reached_goal"]
        )
    final, status = summary["final_error"], summary["status"]
    where = f"{1e3 * final['position_m']:.1f} mm and {final['heading_deg']:.2f} deg from the goal"
    if status == "collision":
        return f"the robot touched an obstacle at {summary['sim_time_s']:.2f} s sim, {where}"
    if status == "halted":
        return f"{summary['failure']} at {summary['sim_time_s']:.2f} s sim, {where}"
    if status == "never decoded":
        frames = summary["pose_estimate"]["frames"]
        return f"the camera never decoded the robot's tag in {frames} frames, so the robot never moved"
    if status == "planner failed":
        return f"{summary['failure']} while replanning (the run ended at {summary['sim_time_s']:.2f} s sim, {where})"
    if status == "controller failed":
        return f"{summary['failure']} (the run ended at {summary['sim_time_s']:.2f} s sim, {where})"
    if status == "off goal":
        return (
            f"the controller stopped {where}, outside the tolerance "
            f"{1e3 * final['tolerance_m']:.1f} mm / {final['tolerance_deg']:g} deg"
        )
    if summary.get("failure"):  # held by the loop until the timeout
        return f"timed out after {summary['sim_time_s']:.2f} s sim, {where}: {summary['failure']}"
    return f"timed out after {summary['sim_time_s']:.2f} s sim, {where} (the controller never finished)"
