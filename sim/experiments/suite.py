"""`diffbot suite`: every scenario file under the given paths, each seed, checked against its [expect] table.

A scenario without an [expect] table is held to reaching its goal without a collision. Exit 0 when every run
meets its expectations, 1 when any does not (or could not run), 2 for bad input before any run starts.
"""

import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from sim.errors import BadInput
from sim.experiments.progress import ProgressLine
from sim.experiments.runner import RunRecord, RunSpec, run_name, run_one
from sim.loop.experiment import check_rosbag
from sim.loop.summary import figures
from sim.scenario.model import Expectations, Scenario, ScenarioError
from sim.scenario.parse import load_scenario

DEFAULT_EXPECT = Expectations(reached_goal=True, collision=False)


@dataclass(frozen=True)
class Verdict:
    scenario: Scenario
    record: RunRecord
    failures: list[str]

    @property
    def passed(self) -> bool:
        return not self.failures


MAX_SEEDS = 10_000
MAX_SEED = 2**63 - 1


def seed_range(text: str) -> list[int]:
    """`A-B` (inclusive) or `A`: the seeds; BadInput for an empty or malformed range."""
    first, sep, last = text.partition("-")
    try:
        lo, hi = int(first), int(last) if sep else int(first)
    except ValueError:
        raise BadInput(f"--seeds {text!r}: must be A-B or A, whole numbers >= 0") from None
    if lo < 0 or hi < lo:
        raise BadInput(f"--seeds {text!r}: the range is empty")
    if hi - lo >= MAX_SEEDS:
        raise BadInput(f"--seeds {text!r}: at most {MAX_SEEDS} seeds")
    if hi > MAX_SEED:
        raise BadInput(f"--seeds {text!r}: seeds run from 0 to 2**63 - 1 (numpy's generators take no more)")
    return list(range(lo, hi + 1))


def scenario_files(paths: list[str]) -> list[Path]:
    """The .toml files named, and those in the folders named (recursively), in order; none at all is bad input."""
    files: list[Path] = []
    for text in paths:
        path = Path(text)
        if path.is_dir():
            found = sorted(path.rglob("*.toml"))
            if not found:
                raise ScenarioError(f"{path}: a folder with no scenario (.toml) files")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise ScenarioError(f"{path}: no such scenario file or folder")
    return files


def judge(scenario: Scenario, record: RunRecord) -> Verdict:
    """The expectations a run did not meet; a run that did not finish fails with its reason."""
    expect = scenario.expect if scenario.expect != Expectations() else DEFAULT_EXPECT
    if record.summary is None:
        return Verdict(scenario, record, [f"did not run to the end: {record.reason}"])
    return Verdict(scenario, record, expect.failures(figures(record.summary)))


def _weight(scenario: Scenario) -> float:
    """A run's cost, roughly, in runs of one robot in a world that stands still."""
    return max(len(scenario.robots), 1) * (1.5 if scenario.dynamic or scenario.is_fleet else 1.0)


def run_suite(
    paths: list[str],
    seeds: list[int],
    jobs: int,
    junit: str | None,
    time_limit_s: float = 600.0,
    out: str | None = None,
    rosbag: bool = False,
) -> int:
    """Run and judge every scenario x seed; print the table; write JUnit XML if asked; the exit code. out: each
    run's folder is kept there as <scenario>_s<seed>/ (else in a temporary folder, removed); rosbag: with its bag."""
    if junit:
        check_writable(Path(junit))
    files = scenario_files(paths)
    scenarios = [load_scenario(str(path)) for path in files]  # every file is checked before any run starts
    for scenario in scenarios if rosbag else ():
        check_rosbag(scenario)
    if out is not None:
        folders = [run_name(scenario.name, 0, {}) for scenario in scenarios]
        if len(set(folders)) != len(folders):
            first = next(s.name for s, folder in zip(scenarios, folders) if folders.count(folder) > 1)
            raise BadInput(f"--out: two scenarios are named as {first!r}: their runs' folders could not be told apart")
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="diffbot-suite-") as work:
        specs = [
            (
                scenario,
                RunSpec(
                    id=f"{i}-{seed}",
                    scenario=str(path),
                    seed=seed,
                    overrides={},
                    out=f"{work}/{i}-{seed}" if out is None else str(Path(out) / run_name(scenario.name, seed, {})),
                    time_limit_s=time_limit_s,
                    rosbag=rosbag,
                ),
            )
            for i, (path, scenario) in enumerate(zip(files, scenarios))
            for seed in seeds
        ]
        # The costliest runs start first, so that the last to finish is a short one (the report keeps the files'
        # order): a fleet's robots each cost about a run, a world that moves about half a run more.
        order = sorted(range(len(specs)), key=lambda k: -_weight(specs[k][0]))
        records: list = [None] * len(specs)
        report = ProgressLine("suite", len(specs))
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(run_one, specs[k][1]): k for k in order}
            for future in as_completed(futures):
                k = futures[future]
                records[k] = future.result()
                report.tick(failed=not judge(specs[k][0], records[k]).passed, note=specs[k][0].name)
        report.close()
    verdicts = [judge(scenario, record) for (scenario, _), record in zip(specs, records)]
    print(verdict_table(verdicts))
    passed = sum(v.passed for v in verdicts)
    print(f"{passed} passed, {len(verdicts) - passed} failed in {time.perf_counter() - started:.1f} s")
    if junit:
        write_junit(verdicts, Path(junit), time.perf_counter() - started)
    if passed == len(verdicts):
        return 0
    first = next(v for v in verdicts if not v.passed)
    print(
        f"diffbot: {len(verdicts) - passed} of {len(verdicts)} runs did not meet their [expect] table; the first, "
        f"{first.scenario.name} seed {first.record.spec.seed}: {first.failures[0]}",
        file=sys.stderr,
    )
    return 1


def verdict_table(verdicts: list[Verdict]) -> str:
    width = max([len(v.scenario.name) for v in verdicts] + [8])
    lines = [f"{'scenario':<{width}}  seed  result  expectations not met"]
    for v in verdicts:
        failures = "; ".join(v.failures) if v.failures else "-"
        lines.append(
            f"{v.scenario.name:<{width}}  {v.record.spec.seed:>4}  {'pass' if v.passed else 'FAIL':<6}  {failures}"
        )
    return "\n".join(lines)


def check_writable(path: Path, option: str = "--junit") -> None:
    """An output file must be writable, found before the runs rather than after them: opened for appending (and
    removed again if it was not there), which /proc, a read-only mount or a folder in the way all refuse."""
    existed = path.exists()
    try:
        if path.is_dir():
            raise IsADirectoryError(21, "a folder is in the way")
        with open(path, "ab"):
            pass
    except OSError as error:
        raise BadInput(f"{option} {path}: cannot write a file there ({error.strerror or error})") from None
    if not existed:
        path.unlink(missing_ok=True)


def write_junit(verdicts: list[Verdict], path: Path, seconds: float) -> None:
    """JUnit XML as CI systems read it: one testcase per scenario x seed, a failure per unmet expectation."""
    failed = sum(not v.passed for v in verdicts)
    suites = ET.Element("testsuites", tests=str(len(verdicts)), failures=str(failed), time=f"{seconds:.3f}")
    suite = ET.SubElement(
        suites, "testsuite", name="diffbot suite", tests=str(len(verdicts)), failures=str(failed), time=f"{seconds:.3f}"
    )
    for v in verdicts:
        case = ET.SubElement(
            suite,
            "testcase",
            classname=f"diffbot.{v.scenario.name}",
            name=f"{v.scenario.name} seed {v.record.spec.seed}",
            file=v.scenario.source,
            time=f"{v.record.wall_s:.3f}",
        )
        for failure in v.failures:
            ET.SubElement(case, "failure", message=failure, type="expectation").text = failure
    ET.indent(suites)
    try:
        path.write_text(ET.tostring(suites, encoding="unicode", xml_declaration=True) + "\n")
    except OSError as error:
        raise BadInput(f"--junit {path}: cannot write ({error.strerror or error})") from None
