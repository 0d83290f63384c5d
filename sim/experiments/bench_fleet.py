"""`diffbot bench --only fleet`: several robots under one camera. Every shipped fleet scenario over five seeds (and
four_cross under the other coordination); then the loop's speed with 1, 2, 4 and 8 robots beside bare physics of the
same model (mj_step alone, every robot's own voltages replayed)."""

import statistics

from sim.experiments.bare import bare_physics_rtf
from sim.experiments.tables import Table
from sim.loop.experiment import run
from sim.scenario.parse import load_scenario, parse_scenario

FLEET_SCENARIOS = (
    ("corridor_swap", None),
    ("four_cross", None),
    ("four_cross", "prioritized"),
    ("paper_three", None),
)
SEEDS = (0, 1, 2, 3, 4)
SIZES = (1, 2, 4, 8)


def bench_fleet(quick: bool) -> list[Table]:
    seeds = SEEDS[:2] if quick else SEEDS
    rows = []
    for name, coordination in FLEET_SCENARIOS:
        scenario = load_scenario(name, None if coordination is None else {"fleet.coordination": coordination})
        summaries = [run(scenario, seed=seed).summary for seed in seeds]
        robots = [robot for s in summaries for robot in s["robots"]]
        decoded = min(r["pose_estimate"]["detected"] / r["pose_estimate"]["frames"] for r in robots)
        made = [s["makespan_s"] for s in summaries if s["makespan_s"] is not None]
        rows.append(
            [
                name,
                scenario.fleet.coordination,
                len(scenario.robots),
                len(summaries),
                sum(s["reached_goal"] for s in summaries),
                sum(s["collision"] for s in summaries),
                1e3 * min(s["min_separation_m"] for s in summaries),
                100 * decoded,
                1e3 * max(r["final_error"]["position_m"] for r in robots),
                statistics.median(made) if made else None,
                statistics.median(sum(r["replans"] for r in s["robots"]) for s in summaries),
                sum(r["safety_stops"] for r in robots),
                statistics.median(s["real_time_factor"] for s in summaries),
            ]
        )
    header = [
        "scenario",
        "coordination",
        "robots",
        "runs",
        "all on goal",
        "contact",
        "min separation mm (worst)",
        "decoded % (worst robot)",
        "final error mm (worst)",
        "makespan s (median)",
        "replans (median)",
        "safety stops",
        "x real time (median)",
    ]
    worlds = Table(f"Fleets: each shipped fleet scenario, seeds {list(seeds)}", header, rows)
    speed = []
    for n in SIZES[:3] if quick else SIZES:
        scenario = lanes(n)
        result = run(scenario, seed=0)
        s = result.summary
        voltages = [result.robots[r.name].outcome.voltages for r in scenario.robots]
        bare = bare_physics_rtf(scenario, voltages)
        timing = s["timing"]
        wall = s["wall_time_s"]
        speed.append(
            [
                n,
                "yes" if s["reached_goal"] else "NO",
                s["sim_time_s"],
                s["real_time_factor"],
                bare,
                s["real_time_factor"] / bare,
                1e3 * s["min_separation_m"] if s["min_separation_m"] is not None else None,
                *(100 * timing[key] / wall for key in ("render_s", "detect_s", "physics_s", "control_s", "log_s")),
            ]
        )
    header = [
        "robots",
        "all on goal",
        "sim s",
        "x real time",
        "bare physics x real time",
        "loop / bare",
        "min separation mm",
        "render %",
        "detect %",
        "physics %",
        "control %",
        "log %",
    ]
    return [
        worlds,
        Table(
            "Loop speed with N robots (lanes(N): each crosses the arena, next to one going the other "
            "way), seed 0, no recording",
            header,
            speed,
        ),
    ]


def lanes(n: int):
    """A fleet of n robots across the 4 x 3 m arena, each in a lane of its own, every other one the other way: the
    same work per robot whatever n, with robots passing one another a lane apart."""
    spacing = 2.2 / max(n - 1, 1)
    robots = []
    for k in range(n):
        y = 1.5 if n == 1 else 0.4 + k * spacing
        east = k % 2 == 0
        start, goal = (0.5, 3.5) if east else (3.5, 0.5)
        heading = 0.0 if east else 180.0
        robots.append(
            {
                "name": f"r{k}",
                "tag_id": k,
                "start": {"x": start, "y": y, "theta_deg": heading},
                "goal": {"x": goal, "y": y, "theta_deg": heading},
            }
        )
    return parse_scenario({"name": f"lanes_{n}", "arena": {"size": [4.0, 3.0]}, "robots": robots}, f"lanes({n})")
