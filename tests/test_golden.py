"""The house may be rebuilt, the numbers may not move: three runs' summaries against the ones recorded before.

tests/golden/ holds summary.json of `paper_ideal` seed 0, `cluttered` seed 1 and `paper` seed 2 (timings aside) and
tolerances.json. On one machine the loop is deterministic, and the same-machine test holds it to that, number for
number. Across CPUs it is not: OpenBLAS, numpy and OpenCV choose their kernels at run time and round differently, and
the closed loop carries a last-bit difference into the fourth digit (another 2-core machine of this kind gave a final
heading of 0.4464 for 0.4472 deg). So a recorded figure holds to the tolerance scripts/golden_spread.py measured for
it over the kernels a machine of this kind may choose; what none of them moved (statuses, decisions, plan iterations,
echoed settings) holds exactly. A change that means to move the numbers regenerates both with
`python scripts/golden_spread.py` and says why in the commit.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import timeless

import sim

GOLDEN = Path(__file__).resolve().parent / "golden"
TOLERANCES = GOLDEN / "tolerances.json"
RUNS = (("paper_ideal", 0), ("cluttered", 1), ("paper", 2))


def golden_summary(name: str, seed: int) -> dict:
    return timeless(sim.run(sim.load_scenario(name), seed=seed).summary)


def flatten(document, prefix: str = "") -> dict:
    """Every leaf of a JSON document by its dotted path (list items by [index])."""
    if isinstance(document, dict):
        items = document.items()
    elif isinstance(document, list):
        items = ((f"[{i}]", v) for i, v in enumerate(document))
    else:
        return {prefix: document}
    leaves = {}
    for key, value in items:
        joined = f"{prefix}{key}" if key.startswith("[") else (f"{prefix}.{key}" if prefix else key)
        leaves.update(flatten(value, joined))
    return leaves


@pytest.fixture(scope="module")
def summaries() -> dict:
    """Each golden run's summary as this machine gives it, run once for the module's tests."""
    return {f"{name}_{seed}": golden_summary(name, seed) for name, seed in RUNS}


@pytest.mark.parametrize(("name", "seed"), RUNS)
def test_summary_is_the_recorded_one_within_what_other_cpus_move(summaries, name: str, seed: int) -> None:
    """Every recorded figure within its measured cross-CPU tolerance; every other leaf (strings, flags, decisions,
    the figures no kernel moved) exactly; the same keys."""
    key = f"{name}_{seed}"
    recorded = flatten(json.loads((GOLDEN / f"{key}.json").read_text()))
    tolerances = json.loads(TOLERANCES.read_text())["runs"][key]
    got = flatten(summaries[key])
    assert got.keys() == recorded.keys()
    off = {
        path: (got[path], want, tolerances.get(path, 0))
        for path, want in recorded.items()
        if (got[path] != want if path not in tolerances else abs(got[path] - want) > tolerances[path])
    }
    assert not off, f"(got, recorded, tolerance) where they differ: {off}"


def test_the_tolerances_are_narrow_enough_to_catch_a_change() -> None:
    """No tolerance admits a quarter of its figure: a golden test that lets anything through is none. (The widest is
    the final heading's, a tenth: where the robot comes to rest moves most with the last bits.)"""
    document = json.loads(TOLERANCES.read_text())
    for key, tolerances in document["runs"].items():
        recorded = flatten(json.loads((GOLDEN / f"{key}.json").read_text()))
        for path, tolerance in tolerances.items():
            assert tolerance <= 0.25 * abs(recorded[path]), (key, path, tolerance)


def test_two_runs_on_one_machine_agree_number_for_number(summaries) -> None:
    """paper_ideal seed 0 in a fresh process gives this process's summary exactly: no state carried between runs,
    nothing drawn from the clock."""
    code = "import json, sys; from test_golden import golden_summary; json.dump(golden_summary('paper_ideal', 0), sys.stdout)"
    fresh = subprocess.run([sys.executable, "-c", code], cwd=GOLDEN.parent, capture_output=True, text=True, check=True)
    assert json.loads(fresh.stdout) == summaries["paper_ideal_0"]
