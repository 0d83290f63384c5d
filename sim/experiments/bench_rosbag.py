"""`diffbot bench --only rosbag`: what writing the run's ROS 2 bag costs, the same runs with it and without, in turn.

Two measures. The bag's own wall time, as the run times it (`timing.rosbag_s`: every bag call on the loop's thread,
its open and close included) against the rest of the run's; and the difference between the whole `sim.run` with
the bag and without it (folder written and committed), each scenario and seed run alternately (ABBA) so that the
machine's drift falls on both. On a shared machine the difference moves by more than the bag costs; the bag's own
time does not."""

import statistics
import tempfile
import time
from pathlib import Path

from sim.experiments.tables import Table
from sim.loop.experiment import run
from sim.outputs.rosbag import require
from sim.scenario.parse import load_scenario

# The paper's chain, the ideal camera (the fastest runs, where the bag's share is largest) and a world whose obstacles
# move (markers as they go).
SCENARIOS = ("paper", "paper_ideal", "crossing")
SEEDS = (0, 1, 2)


def bench_rosbag(quick: bool) -> list[Table]:
    require()
    from rosbags.rosbag2 import Reader  # the rosbag extra: `diffbot bench` without it runs the other parts

    rows = []
    seeds = SEEDS[:1] if quick else SEEDS
    for record in ("full", "summary"):
        for name in SCENARIOS[:2] if quick else SCENARIOS:
            scenario = load_scenario(name)
            plain, bagged, sizes, messages, sim_s, shares = [], [], [], [], [], []
            for seed in seeds:
                for bag in (False, True, True, False):
                    with tempfile.TemporaryDirectory() as out:
                        started = time.perf_counter()
                        result = run(scenario, seed=seed, out=out, record=record, rosbag=bag)
                        wall = time.perf_counter() - started
                        (bagged if bag else plain).append(wall)
                        if bag:
                            spent = result.summary["timing"]["rosbag_s"]
                            shares.append(100.0 * spent / (wall - spent))
                            sizes.append(sum(p.stat().st_size for p in (Path(out) / "rosbag").iterdir()))
                            with Reader(Path(out) / "rosbag") as reader:
                                messages.append(reader.message_count)
                sim_s.append(result.summary["sim_time_s"])
            without, with_bag = statistics.median(plain), statistics.median(bagged)
            rows.append(
                [
                    name,
                    record,
                    len(seeds),
                    statistics.median(sim_s),
                    statistics.median(shares),
                    max(shares),
                    without,
                    with_bag,
                    100.0 * (with_bag - without) / without,
                    statistics.median(messages),
                    statistics.median(sizes) / 1e6,
                ]
            )
    header = [
        "scenario",
        "record",
        "seeds",
        "sim s",
        "bag's own time %",
        "max %",
        "wall s, no bag",
        "wall s, with bag",
        "difference %",
        "messages",
        "bag MB",
    ]
    title = "Writing the ROS 2 bag (--rosbag): the same runs without and with it, ABBA order, medians"
    return [Table(title, header, rows)]
