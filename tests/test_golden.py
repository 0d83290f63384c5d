"""The house may be rebuilt, the numbers may not move: three runs' summaries against the ones recorded before.

tests/golden/ holds summary.json of `paper_ideal` seed 0, `cluttered` seed 1 and `paper` seed 2 as the loop gave
them before `sim/` was split into wings (timings aside). A change that moves any number fails here, and whoever
means it to regenerates the files with `python tests/test_golden.py` and says why in the commit.
"""

import json
import sys
from pathlib import Path

import pytest
from conftest import timeless

import sim

GOLDEN = Path(__file__).resolve().parent / "golden"
RUNS = (("paper_ideal", 0), ("cluttered", 1), ("paper", 2))


def golden_summary(name: str, seed: int) -> dict:
    return timeless(sim.run(sim.load_scenario(name), seed=seed).summary)


@pytest.mark.parametrize(("name", "seed"), RUNS)
def test_summary_is_number_for_number_the_recorded_one(name: str, seed: int) -> None:
    """The run's summary equals the recorded one exactly: every float to its last printed digit."""
    recorded = json.loads((GOLDEN / f"{name}_{seed}.json").read_text())
    assert golden_summary(name, seed) == recorded


if __name__ == "__main__":  # regenerate, on purpose only
    for name, seed in RUNS:
        text = json.dumps(golden_summary(name, seed), indent=1, sort_keys=True)
        (GOLDEN / f"{name}_{seed}.json").write_text(text)
        print(f"wrote {name}_{seed}.json", file=sys.stderr)
