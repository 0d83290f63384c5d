"""The `diffbot` command line (contract): run, plan, bench. Exit 0 success, 1 failed run or plan, 2 bad input."""

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

from planner.problem import NoPathError
from sim.camera import RenderError
from sim.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class CliError(Exception):
    """A failure reported as one line on stderr with its exit code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        raise CliError(f"{self.prog}: {message}", EXIT_BAD_INPUT)


def seed_value(text: str) -> int:
    """--seed: a whole number >= 0 (numpy's generators take no negative seeds)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, not {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must not be negative, not {value}")
    return value


def plan_json(scenario_name: str, seed: int, plan) -> dict:
    """The contract's `diffbot plan` document."""
    return {
        "scenario": scenario_name,
        "seed": seed,
        "length_m": round(plan.length, 6),
        "inflation_m": round(plan.inflation, 6),
        "plan_time_s": round(plan.plan_time_s, 4),
        "iterations": plan.iterations,
        "evaluations": plan.evaluations,
        "cost_history": [round(float(c), 6) for c in plan.cost_history],
        "path": [[round(float(x), 6), round(float(y), 6)] for x, y in plan.path],
    }


def cmd_plan(args: argparse.Namespace) -> int:
    from sim.planning import plan_scenario

    scenario = load_scenario(args.scenario)
    plan = plan_scenario(scenario, args.seed)
    json.dump(plan_json(scenario.name, args.seed, plan), sys.stdout)
    sys.stdout.write("\n")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from sim.run import run_scenario

    scenario = load_scenario(args.scenario)
    try:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise CliError(
            f"--out {args.out}: cannot create the output directory ({error.strerror or error})", EXIT_BAD_INPUT
        ) from None
    # The progress bar redraws one line: only on a terminal, never into a CI log.
    summary = run_scenario(scenario, args.out, args.seed, progress=not args.quiet and sys.stderr.isatty())
    return EXIT_OK if summary["reached_goal"] and not summary["collision"] else EXIT_FAILED


def cmd_bench(args: argparse.Namespace) -> int:
    from sim.bench import run_benchmarks

    run_benchmarks(args.only, quick=args.quick)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="diffbot", description="PSO path planning and camera-in-the-loop tracking testbed")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = commands.add_parser("run", help="plan with PSO, then simulate the closed loop to the goal")
    run.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help="a .toml path or a shipped scenario name")
    run.add_argument("--out", default="out", help="directory for run.rrd, summary.json, plan.png")
    run.add_argument("--seed", type=seed_value, default=0)
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(handler=cmd_run)
    plan = commands.add_parser("plan", help="plan only; print the plan as JSON")
    plan.add_argument("scenario")
    plan.add_argument("--seed", type=seed_value, default=0)
    plan.set_defaults(handler=cmd_plan)
    bench = commands.add_parser("bench", help="run the benchmarks and print their table")
    bench.add_argument("--only", choices=["planner", "camera", "loop"], action="append", help="one part (repeatable)")
    bench.add_argument("--quick", action="store_true", help="fewer scenarios and frames, for a smoke test")
    bench.set_defaults(handler=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; the last stderr line of a failure says what went wrong."""
    try:
        args = build_parser().parse_args(argv)
        handler: Callable[[argparse.Namespace], int] = args.handler
        return handler(args)
    except CliError as error:
        return _fail(str(error), error.code)
    except ScenarioError as error:
        return _fail(f"bad scenario: {error}", EXIT_BAD_INPUT)
    except NoPathError as error:
        return _fail(f"no path: {error}", EXIT_FAILED)
    except RenderError as error:
        return _fail(f"cannot render: {error}", EXIT_FAILED)
    except KeyboardInterrupt:
        return _fail("interrupted", EXIT_FAILED)


def _fail(message: str, code: int) -> int:
    print(f"diffbot: {message}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
