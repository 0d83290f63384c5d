"""`diffbot bench`: the planner against the exact optimum, the camera's accuracy and cost, the loop's real-time factor.

Every figure comes from a run of this module on the machine at hand; scenarios and seeds are fixed.
"""

import dataclasses
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import mujoco

from sim.experiments.bare import bare_physics_rtf
from sim.experiments.bench_camera import bench_camera
from sim.experiments.bench_dynamic import bench_dynamic
from sim.experiments.bench_fleet import bench_fleet
from sim.experiments.bench_planner import bench_planner
from sim.experiments.bench_rosbag import bench_rosbag
from sim.experiments.progress import ProgressLine
from sim.experiments.random_scenarios import benchmark_scenarios
from sim.experiments.tables import Table
from sim.loop.experiment import run
from sim.loop.planning import default_robot
from sim.loop.summary import figures
from sim.scenario.parse import load_scenario

# The benches vary the camera and the odometry themselves, so they start from `paper_ideal` (paper's world with
# the ideal camera), not from `paper`, whose own chain is a profile of the loop bench.
LOOP_SCENARIOS = ("paper_ideal", "cluttered", "narrow_gap", "behind_wall")
LOOP_RANDOM_EVERY = 3  # every third of the planner's random scenarios runs in the loop too


# The loop's camera, three ways: the default (area-of-interest windows), the full-frame path it replaced, and
# issue 12's every imperfection at once (with the windows).
EVERYTHING_CAMERA = {
    "latency_s": 0.1,
    "exposure_s": 0.02,
    "dropout": 0.2,
    "dropout_burst_frames": 3.0,
    "distortion": (-0.2, 0.0, 0.0, 0.0, 0.0),
    "calibration": "board",
    "defocus_px": 0.8,
    "vignetting": 0.35,
    "stream_jpeg_quality": 75,
    "noise_std": 4.0,
}
LOOP_PROFILES = (
    ("ideal camera, windows", {}, {}),
    ("ideal camera, full frames", {"aoi": False, "record_fps": 30.0}, {}),
    ("every imperfection, windows", EVERYTHING_CAMERA, None),
)


def bench_loop(quick: bool) -> list[Table]:
    """Closed-loop runs of shipped and random scenarios under each camera profile: outcome, errors, the loop's
    real-time factor beside bare physics' (mj_step alone on the same model, the run's own motor voltages replayed
    step by step, measured right after; and, for reference, the same step count with the robot at rest),
    their ratio, and the wall-time split; then the ratio's median per profile."""
    scenarios = [load_scenario(name) for name in (LOOP_SCENARIOS[:2] if quick else LOOP_SCENARIOS)]
    if not quick:
        scenarios += benchmark_scenarios(default_robot())[::LOOP_RANDOM_EVERY]
    rows, medians = [], []
    paper = load_scenario("paper")
    paper_chain = ("the paper's chain (`paper`)", dataclasses.asdict(paper.camera), dataclasses.asdict(paper.odometry))
    with tempfile.TemporaryDirectory() as out:
        for label, camera, odometry in (*LOOP_PROFILES, paper_chain):
            ratios = []
            for scenario in scenarios:
                variant = dataclasses.replace(
                    scenario,
                    camera=dataclasses.replace(scenario.camera, **camera),
                    odometry=dataclasses.replace(scenario.odometry, **(IMPERFECT_ODOMETRY if odometry is None else {})),
                )
                result = run(variant, seed=0, out=out)
                s = result.summary
                bare = bare_physics_rtf(variant, result.outcome.voltages)
                at_rest = bare_physics_rtf(variant, result.outcome.voltages, replay=False)
                ratios.append(s["real_time_factor"] / bare)
                rows.append(_loop_row(label, variant.name, s, bare, at_rest))
            medians.append([label, len(ratios), statistics.median(ratios), min(ratios), max(ratios)])
    header = [
        "camera",
        "scenario",
        "goal",
        "sim s",
        "x real time",
        "bare physics x real time",
        "loop / bare",
        "bare, at rest",
        "loop / bare at rest",
        "final mm",
        "final deg",
        "cross-track RMS mm",
        "windows %",
        "render ms/frame",
        "detect ms/frame",
        "physics s",
        "control s",
        "log s",
    ]
    title = "Closed loop: shipped and random scenarios, 640 x 480 at 30 Hz in the loop, physics 2 ms, seed 0"
    summary = Table("Loop / bare physics, per camera", ["camera", "runs", "median", "min", "max"], medians)
    return [Table(title, header, rows), summary]


def _loop_row(label: str, name: str, s: dict, bare: float, at_rest: float) -> list:
    t, frames, f = s["timing"], s["pose_estimate"]["frames"], figures(s)
    return [
        label,
        name,
        "yes" if f["reached_goal"] else "NO",
        f["sim_time_s"],
        f["real_time_factor"],
        bare,
        f["real_time_factor"] / bare,
        at_rest,
        f["real_time_factor"] / at_rest,
        1e3 * f["final_position_m"],
        f["final_heading_deg"],
        1e3 * f["cross_track_rms_m"],
        100.0 * s["pose_estimate"]["windows"] / frames,
        1e3 * t["render_s"] / frames,
        1e3 * t["detect_s"] / frames,
        t["physics_s"],
        t["control_s"],
        t["log_s"],
    ]


# Encoders as issue 12 puts them: 1920 counts a turn, a radius believed 0.8 % large, a half-track 1.5 % small.
IMPERFECT_ODOMETRY = {"encoder_cpr": 1920, "wheel_radius_error": 0.008, "half_track_error": -0.015}
ESTIMATOR_ROWS = [({"latency_s": latency}, kind) for latency in (0.0, 0.05, 0.1, 0.2) for kind in ("fused", "reset")]
ESTIMATOR_ROWS += [
    ({"dropout": dropout, "dropout_burst_frames": 3.0}, kind) for dropout in (0.3, 0.6) for kind in ("fused", "reset")
]
# Someone walks under the camera: every frame lost for 2 s from 4 s in, mid-path on every scenario here.
ESTIMATOR_ROWS += [({"occlusion_start_s": 4.0, "occlusion_s": 2.0}, kind) for kind in ("fused", "reset")]


def bench_estimators(quick: bool) -> list[Table]:
    """Latency and dropout against the two estimators, with imperfect encoders: the value of the fusion, measured."""
    scenarios = [load_scenario(name) for name in (LOOP_SCENARIOS[:1] if quick else LOOP_SCENARIOS)]
    odometry = dataclasses.replace(scenarios[0].odometry, **IMPERFECT_ODOMETRY)
    rows = []
    for camera_settings, kind in ESTIMATOR_ROWS:
        outcomes = []
        for scenario in scenarios:
            variant = dataclasses.replace(
                scenario,
                camera=dataclasses.replace(scenario.camera, **camera_settings),
                estimator=dataclasses.replace(scenario.estimator, kind=kind),
                odometry=odometry,
            )
            outcomes.append(figures(run(variant, seed=0).summary))
        rows.append(
            [
                ", ".join(f"{k} {v:g}" for k, v in camera_settings.items()),
                kind,
                f"{sum(s['reached_goal'] for s in outcomes)} / {len(outcomes)}",
                1e3 * statistics.median(s["final_position_m"] for s in outcomes),
                1e3 * max(s["final_position_m"] for s in outcomes),
                max(s["final_heading_deg"] for s in outcomes),
                1e3 * statistics.median(s["cross_track_rms_m"] for s in outcomes),
                1e3 * statistics.median(s["fused_position_rms_m"] for s in outcomes),
            ]
        )
    header = [
        "camera",
        "estimator",
        "goal",
        "final mm (median)",
        "final mm (worst)",
        "final deg (worst)",
        "cross-track RMS mm",
        "estimate RMS mm",
    ]
    names = ", ".join(s.name for s in scenarios)
    title = f"Estimators: {names}; encoders of 1920 counts, radius +0.8 %, half-track -1.5 %; seed 0"
    return [Table(title, header, rows)]


CONTROLLERS = ("samson", "pure_pursuit")


def bench_controllers(quick: bool) -> list[Table]:
    """The shipped controllers on the same plans in the loop: tracking, final error and time to goal."""
    scenarios = [load_scenario(name) for name in (LOOP_SCENARIOS[:2] if quick else LOOP_SCENARIOS)]
    if not quick:
        scenarios += benchmark_scenarios(default_robot())[::LOOP_RANDOM_EVERY]
    rows = []
    for kind in CONTROLLERS:
        outcomes = []
        for scenario in scenarios:
            variant = dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller, kind=kind))
            outcomes.append(figures(run(variant, seed=0).summary))
        reached = [s for s in outcomes if s["reached_goal"]]
        rows.append(
            [
                kind,
                f"{len(reached)} / {len(outcomes)}",
                1e3 * statistics.median(s["cross_track_rms_m"] for s in outcomes),
                1e3 * max(s["cross_track_max_m"] for s in outcomes),
                1e3 * statistics.median(s["final_position_m"] for s in outcomes),
                max(s["final_heading_deg"] for s in outcomes),
                statistics.median(s["sim_time_s"] / s["plan_length_m"] for s in outcomes),
            ]
        )
    header = [
        "controller",
        "goal",
        "cross-track RMS mm (median)",
        "cross-track max mm (worst)",
        "final mm (median)",
        "final deg (worst)",
        "s to goal per m of path (median)",
    ]
    title = (
        f"Controllers: the same PSO plans of {len(scenarios)} shipped and random scenarios, camera in the loop, seed 0"
    )
    return [Table(title, header, rows)]


PARTS = {
    "planner": bench_planner,
    "camera": bench_camera,
    "loop": bench_loop,
    "controllers": bench_controllers,
    "estimators": bench_estimators,
    "dynamic": bench_dynamic,
    "rosbag": bench_rosbag,
    "fleet": bench_fleet,
}
# What each part measures, as BENCHMARKS.md says it above the part's tables.
ABOUT = {
    "planner": "Every shipped planner against the exact tangent-graph optimum on the same seeded random worlds (sparse "
    "4 x 3 m, dense 6 x 4.5 m, 20 x 15 m halls of 200 obstacles), beside pyswarms' GlobalBestPSO on the same cost "
    "and budget (the `bench` extra) and OMPL's planners at PSO's median time and at 1 s (the `ompl` extra); every "
    "path is checked against the clearance. Then how each planner's time and ratio grow with the obstacles.",
    "camera": "The decoder on rendered frames of random poses, one imperfection of a real camera at a time, then the "
    "paper's own chain (all of its at once) and three rows at 1280 x 960: around the loop's prediction, without one "
    "(the full-frame search), tracked from a pose 2 mm and 0.5 deg off, and in an area-of-interest window; against "
    "MuJoCo's truth and beside AprilTag 3 (pupil-apriltags, the `bench` extra, 2x upsampled) on the same frames, its "
    "corners through the same pose fit. Times, every decoder on one thread: a decode round the prediction, the "
    "search, a tracked frame (and the same frame tracked by the edges alone, `detector.pattern_fit = false`: the "
    "tracked path before the pattern fit), and AprilTag 3 on the frame 2x and as it comes (decimation 1).",
    "loop": "Closed-loop runs under each camera profile: each run's real-time factor beside bare physics' (mj_step "
    "alone on the same model, the run's own voltages replayed, best of 3, measured right after; and the same steps "
    "with the robot at rest), their ratio, and where the wall time went.",
    "controllers": "The shipped controllers on the same PSO plans, camera in the loop.",
    "estimators": "The two estimators under camera latency, lost frames and an occlusion, with miscalibrated "
    "1920-count encoders.",
    "dynamic": "Worlds that move: every shipped dynamic scenario over five seeds, replanning on change, and planned "
    "once; every replan of `patrol` (ten obstacles) solved by the warm PSO, a cold PSO at the same budget and the "
    "exact planner; the loop's speed with three movers replanning at 2 Hz beside bare physics.",
    "rosbag": "What `--rosbag` costs: the same runs (whole `sim.run` calls, folder committed) without the bag and "
    "with it, in ABBA order, with the recording and with the summary alone (the `rosbag` extra); the bag's own time "
    "is `timing.rosbag_s` against the rest of the bagged run.",
    "fleet": "Several robots under one camera: every shipped fleet scenario over five seeds (and `four_cross` "
    "prioritized as well as replanning), then the loop's speed with 1, 2, 4 and 8 robots beside bare physics of the "
    "same model (mj_step alone, every robot's own voltages replayed, best of 3).",
}


def run_benchmarks(
    only: list[str] | None, quick: bool = False, json_path: Path | None = None, markdown_path: Path | None = None
) -> None:
    """Run the parts asked for (all by default) and print their tables; also as JSON and as BENCHMARKS.md if asked."""
    done: list[tuple[str, list[Table], float]] = []
    names = only or list(PARTS)
    report = ProgressLine("bench", len(names), unit="parts")
    for name in names:
        started = time.perf_counter()
        tables = PARTS[name](quick)
        seconds = time.perf_counter() - started
        if report.live:  # the live line, out of the tables' way
            sys.stderr.write("\r\033[K")
        print("\n\n".join(t.text() for t in tables))
        print(f"({name}: {seconds:.0f} s)\n", flush=True)
        done.append((name, tables, seconds))
        report.tick(note=name)
    report.close()
    if json_path is not None:
        document = [t.json() for _, tables, _ in done for t in tables]
        json_path.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n")
    if markdown_path is not None:
        markdown_path.write_text(benchmarks_markdown(done, quick) + kept_part(markdown_path))


# BENCHMARKS.md's hand-written part starts at this line; writing the tables anew keeps it.
KEPT_MARKER = "<!-- kept:"


def kept_part(path: Path) -> str:
    """The hand-written end of an existing BENCHMARKS.md (from KEPT_MARKER on), to follow the tables; "" for none."""
    text = path.read_text() if path.is_file() else ""
    at = text.find(KEPT_MARKER)
    return "" if at < 0 else "\n" + text[at:]


def benchmarks_markdown(done: list[tuple[str, list[Table], float]], quick: bool) -> str:
    """BENCHMARKS.md: where and how the figures were measured, then each part's tables as printed."""
    versions = f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}, OpenCV {cv2.__version__}"
    command = "diffbot bench" + "".join(f" --only {name}" for name, _, _ in done) * (len(done) < len(PARTS))
    lines = [
        "# Benchmarks",
        "",
        f"Written by `{command}{' --quick' if quick else ''} --markdown BENCHMARKS.md` on {time.strftime('%Y-%m-%d')}: "
        f"{os.cpu_count()} cores ({platform.machine()}), no GPU (the software renderer, llvmpipe), {versions}. "
        "`make bench` installs the `bench` extra (pyswarms, AprilTag 3) for the peers' rows first. Timings on a "
        "shared virtual machine move by 20-40 % from run to run; the ratios to bare physics move less.",
    ]
    for name, tables, seconds in done:
        lines += ["", f"## {name.capitalize()}", "", ABOUT[name], "", "```"]
        lines += ["\n\n".join(t.text() for t in tables), f"({name}: {seconds:.0f} s)", "```"]
    return "\n".join(lines) + "\n"
