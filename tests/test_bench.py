"""diffbot bench's tables as data: the same table printed, as JSON (contract) and in BENCHMARKS.md."""

import json

import pytest

from sim.cli import build_parser, main
from sim.experiments.bench import ABOUT, PARTS, benchmarks_markdown
from sim.experiments.tables import Table

TABLE = Table("Planners: a title", ["planner", "plans", "ratio median", "time ms"], [["pso", 3, "1.00003", 4.5e-2]])


def test_a_table_as_json_is_keyed_by_its_printed_headers_with_numbers_as_numbers():
    document = TABLE.json()
    assert document == {
        "title": "Planners: a title",
        "rows": [{"planner": "pso", "plans": 3, "ratio median": 1.00003, "time ms": 0.045}],
    }
    assert json.loads(json.dumps(document, allow_nan=False)) == document
    assert Table("t", ["x"], [[float("nan")]]).json()["rows"] == [{"x": None}]


def test_every_part_can_be_asked_for_by_name_and_says_what_it_measures():
    bench = next(a for a in build_parser()._subparsers._group_actions[0].choices["bench"]._actions if a.dest == "only")
    assert list(bench.choices) == list(PARTS) == list(ABOUT)


def test_the_markdown_holds_each_part_as_printed():
    text = benchmarks_markdown([("planner", [TABLE], 8.0)], quick=True)
    assert text.startswith("# Benchmarks\n") and "## Planner" in text
    assert TABLE.text() in text and "(planner: 8 s)" in text and "--only planner --quick" in text


@pytest.mark.parametrize("option", ["--json", "--markdown"])
def test_an_output_that_cannot_be_written_is_refused_before_any_benchmark_runs(tmp_path, capsys, option):
    assert main(["bench", "--only", "planner", option, str(tmp_path / "missing" / "out")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"diffbot: {option} {tmp_path / 'missing' / 'out'}: cannot write a file there"
    ]


@pytest.mark.slow
def test_the_quick_planner_bench_writes_its_table_as_json_and_markdown(tmp_path, capsys):
    """`diffbot bench --only planner --quick` end to end (40 s): the printed tables are the ones in both files, and
    no planner's path, ours or OMPL's, breaks the clearance."""
    assert (
        main(
            [
                "bench",
                "--only",
                "planner",
                "--quick",
                "--json",
                str(tmp_path / "b.json"),
                "--markdown",
                str(tmp_path / "B.md"),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    sparse, dense, halls, growth = json.loads((tmp_path / "b.json").read_text())
    for table in (sparse, dense, halls, growth):
        assert table["title"] in printed and table["title"] in (tmp_path / "B.md").read_text()
    assert {row["planner"] for row in sparse["rows"]} >= {"pso: clusters + archive + taut refinement"}
    assert any(row["planner"].startswith("OMPL BITstar") for row in dense["rows"])
    assert all(row["violations"] == 0 for table in (sparse, dense, halls) for row in table["rows"])
    assert [row["obstacles"] for row in growth["rows"]] == [5, 10, 20, 50]


@pytest.mark.slow
def test_the_quick_rosbag_bench_measures_the_bag_beside_the_same_runs_without(capsys):
    """`diffbot bench --only rosbag --quick` (a minute): a row per scenario and record, the bag's own time a share of
    the run that is neither nothing nor all of it, and the bags' messages and size as a run writes them."""
    from sim.experiments.bench_rosbag import bench_rosbag

    (table,) = bench_rosbag(quick=True)
    rows = table.json()["rows"]
    assert [(row["scenario"], row["record"]) for row in rows] == [
        ("paper", "full"),
        ("paper_ideal", "full"),
        ("paper", "summary"),
        ("paper_ideal", "summary"),
    ]
    for row in rows:
        assert 0.5 < row["bag's own time %"] <= row["max %"] < 60
        assert row["messages"] > 5000 and 5 < row["bag MB"] < 30
