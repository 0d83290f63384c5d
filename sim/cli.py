"""The `diffbot` command line (contract), a thin caller of the Python API.

Exit codes: 0 success; 1 the run or plan failed (collision, timeout, off goal, no path, an invalid path,
an output that cannot be written); 2 bad input (scenario, option, an --out another run holds);
130 interrupted (Ctrl-C), 143 terminated (SIGTERM). On every failure the last stderr line says why.
Only the standard library is imported before main() runs, so Ctrl-C at any moment ends without a traceback.
"""

import argparse
import importlib
import json
import os
import signal
import sys
from collections.abc import Callable

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


class CliError(Exception):
    """A failure reported as one line on stderr with its exit code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that it unwinds exactly as Ctrl-C does."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, raised as a subclass: CPython marks a process whose exec()'d code (a dataclass's generated
    __init__, while a module is imported) raised KeyboardInterrupt itself to die by SIGINT at exit, even when the
    interrupt was caught; a subclass is not marked, so the run ends with its own exit code (130)."""


# The signal this process was asked to stop by, once it was: an error raised while it unwinds (a module whose
# initialisation the interrupt broke reports "initialization failed" or a RuntimeError) is the signal's.
_SIGNALLED: list[type[KeyboardInterrupt]] = []


def _ignored(signum, frame) -> None:
    """A signal noted and let go. Not SIG_IGN: an ignored signal stays ignored in every process started after it
    (a sweep's next run, which its stop could then not end), a handler does not survive exec."""


def _on_sigterm(signum, frame) -> None:
    # A second SIGTERM while the first unwinds would cut the recording's write short: ignore it.
    signal.signal(signal.SIGTERM, _ignored)
    _SIGNALLED.append(Terminated)
    raise Terminated()


def _on_sigint(signum, frame) -> None:
    # As for SIGTERM: one Ctrl-C unwinds, a second while it does is ignored.
    signal.signal(signal.SIGINT, _ignored)
    _SIGNALLED.append(Interrupted)
    raise Interrupted()


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        command = self.prog.removeprefix("diffbot").strip()  # the CLI's line already begins "diffbot: "
        raise CliError(f"{command}: {message}" if command else message, EXIT_BAD_INPUT)


def seed_value(text: str) -> int:
    """--seed: a whole number from 0 to 2**63 - 1 (numpy's generators take no negative seeds)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, not {text!r}") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"must lie in 0..2**63 - 1, not {value}")
    return value


def plan_json(scenario, seed: int, plan) -> dict:
    """The contract's `diffbot plan` document, with the start and goal poses (an external controller's task)."""
    import math

    def pose(p) -> dict:
        return {"x": p.x, "y": p.y, "theta_deg": round(math.degrees(p.theta), 9)}

    return {
        "scenario": scenario.name,
        "seed": seed,
        "start": pose(scenario.start),
        "goal": pose(scenario.goal),
        "length_m": round(plan.length, 6),
        "inflation_m": round(plan.inflation, 6),
        "plan_time_s": round(plan.plan_time_s, 4),
        "iterations": plan.iterations,
        "evaluations": plan.evaluations,
        "cost_history": [round(float(c), 6) for c in plan.cost_history],
        "path": [[round(float(x), 6), round(float(y), 6)] for x, y in plan.path],
    }


def cmd_plan(args: argparse.Namespace) -> int:
    from sim.loop.planning import plan_scenario
    from sim.scenario.parse import load_scenario
    from sim.scenario.validate import check_world
    from sim.world.build import build_model
    from sim.world.robot import robot_params

    scenario = load_scenario(args.scenario)
    if scenario.is_fleet:
        from sim.loop.fleet import Fleet

        # A fleet's robots plan in turn, each round those before it: as its run plans them.
        with Fleet(scenario) as fleet:
            plans = fleet.reset(args.seed)
        robots = [
            {"name": r.name, **plan_json(scenario.lane(i), args.seed, plans[r.name])}
            for i, r in enumerate(scenario.robots)
        ]
        document = {"scenario": scenario.name, "seed": args.seed, "coordination": scenario.fleet.coordination}
        print(json.dumps({**document, "robots": robots}, allow_nan=False))
        return EXIT_OK
    model = build_model(scenario.world)
    robot = robot_params(model)
    # The same world checks as `run`, so the two agree on what is valid.
    check_world(scenario, model, robot)
    plan = plan_scenario(scenario, args.seed, robot)
    print(json.dumps(plan_json(scenario, args.seed, plan), allow_nan=False))
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    import sim
    from sim.loop.summary import failure_line, result_line

    values = overrides(args.set)
    if args.tuio is not None:
        from sim.links.tuio import parse_address

        parse_address(args.tuio, "--tuio")  # named as the option it came from, not as the scenario's key
        values["tuio.address"] = args.tuio
    scenario = sim.load_scenario(args.scenario, values)
    # The progress bar redraws one line: only on a terminal, never into a CI log.
    progress = not args.quiet and sys.stderr.isatty()
    result = sim.run(
        scenario,
        seed=args.seed,
        out=args.out,
        progress=progress,
        record=args.record,
        realtime=args.realtime,
        control=args.control,
        control_timeout_s=args.control_timeout,
        rosbag=args.rosbag,
        ros2=args.ros2,
        ros2_control=args.ros2_control,
    )
    print(result_line(result.summary))
    if result.ok:
        return EXIT_OK
    print(f"diffbot: {failure_line(result.summary)}", file=sys.stderr)
    return EXIT_FAILED


def overrides(options: list[str]) -> dict:
    """--set KEY=VALUE options (one value each) as dotted keys."""
    from sim.scenario.overrides import parse_set

    values = {}
    for option in options:
        key, parsed = parse_set(option)
        if len(parsed) != 1:
            raise CliError(f"--set {key}: run takes one value; diffbot sweep takes several", EXIT_BAD_INPUT)
        values[key] = parsed[0]
    return values


def ranged(cast: type, lo: float, hi: float, unit: str = "") -> Callable[[str], float]:
    """An argparse type: a number of `cast` (int or float) in [lo, hi]."""
    kind = "a whole number" if cast is int else "a number"

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {kind}, not {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must lie in {lo:g}..{hi:g}{unit}, not {value:g}")
        return value

    return parse


jobs_value = ranged(int, 1, 64)
time_limit_value = ranged(float, 1.0, 86400.0, " s")


def cmd_suite(args: argparse.Namespace) -> int:
    from sim.experiments.suite import run_suite, seed_range

    if args.rosbag:
        from sim.outputs.rosbag import require

        if args.out is None:
            raise CliError("suite: --rosbag needs --out: without it the runs' folders are thrown away", EXIT_BAD_INPUT)
        require()  # the extra is there, or the suite is refused before its first run
    return run_suite(args.paths, seed_range(args.seeds), args.jobs, args.junit, out=args.out, rosbag=args.rosbag)


def cmd_sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sim.experiments.suite import seed_range
    from sim.experiments.sweep import connect_ray, execute, plan_sweep
    from sim.outputs.rosbag import require
    from sim.scenario.overrides import parse_set

    sets = [parse_set(option) for option in args.set]
    out = Path(args.out)
    if args.rosbag:
        require()  # the extra is there, or the sweep is refused before its first run
    sweep = plan_sweep(args.scenarios, seed_range(args.seeds), sets, out, args.record, args.time_limit, args.rosbag)
    if args.engine == "ray":
        connect_ray(args.address)
    elif args.address:
        raise CliError("--address is for --engine ray", EXIT_BAD_INPUT)
    return execute(sweep, out, args.jobs, args.engine, args.address, progress=sys.stderr.isatty())


def cmd_calibrate(args: argparse.Namespace) -> int:
    from pathlib import Path

    import mujoco

    from sim.camera.board import calibrate_camera
    from sim.camera.calibration import calibration_json, write_calibration_file
    from sim.camera.pinhole import pinhole_model
    from sim.scenario.parse import load_scenario
    from sim.world.build import board_scene, build_model

    out = Path(args.out)
    if out.is_dir():
        raise CliError(f"--out {args.out}: is a folder; give the YAML file's name", EXIT_BAD_INPUT)
    if not out.absolute().parent.is_dir():
        raise CliError(f"--out {args.out}: the folder {out.absolute().parent} does not exist", EXIT_BAD_INPUT)
    scenario = load_scenario(args.scenario, overrides(args.set))
    calibration = calibrate_camera(board_scene(scenario.world), scenario.camera, views=args.views, seed=args.seed)
    try:
        write_calibration_file(calibration, out)
    except OSError as error:
        raise CliError(f"cannot write {args.out}: {error.strerror or error}", EXIT_FAILED) from None
    # MuJoCo's camera is read only here, to print the truth beside the calibration.
    model = build_model(scenario.world)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    print(json.dumps(calibration_json(calibration, pinhole_model(model, data), str(out)), allow_nan=False))
    return EXIT_OK


views_value = ranged(int, 6, 200)


def cmd_bench(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sim.experiments.bench import run_benchmarks

    outputs = {option: Path(value) for option, value in (("--json", args.json), ("--markdown", args.markdown)) if value}
    for option, path in outputs.items():  # a file that cannot be written is found before the minutes of benchmarks
        if path.is_dir() or not path.absolute().parent.is_dir() or not os.access(path.absolute().parent, os.W_OK):
            raise CliError(f"{option} {path}: cannot write a file there", EXIT_BAD_INPUT)
    run_benchmarks(
        args.only, quick=args.quick, json_path=outputs.get("--json"), markdown_path=outputs.get("--markdown")
    )
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="diffbot", description="PSO path planning and camera-in-the-loop tracking testbed")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = commands.add_parser("run", help="plan, then simulate the closed loop to the goal")
    run.add_argument("scenario", nargs="?", default="paper", help="a .toml path or a shipped scenario name")
    run.add_argument("--out", default="out", help="directory for run.rrd, summary.json, plan.png")
    run.add_argument("--seed", type=seed_value, default=0)
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scenario key (TOML value)")
    run.add_argument("--record", choices=["full", "summary"], default="full", help="summary: summary.json alone")
    run.add_argument(
        "--tuio", metavar="HOST:PORT", help="stream the decoded tag as TUIO 1.1 over UDP (as reacTIVision)"
    )
    run.add_argument("--realtime", action="store_true", help="pace the simulation by the wall clock")
    run.add_argument("--rosbag", action="store_true", help="also write DIR/rosbag/, the run as a ROS 2 bag (MCAP)")
    run.add_argument(
        "--ros2", action="store_true", help="the run is also a live ROS 2 node publishing the bag's topics ([ros2])"
    )
    run.add_argument(
        "--ros2-control",
        action="store_true",
        help="with --ros2: a ROS 2 node's /cmd_vel drives the wheels, in lockstep on /clock unless --realtime",
    )
    run.add_argument("--control", metavar="HOST:PORT", help="listen here for an external controller's wheel commands")
    run.add_argument(
        "--control-timeout",
        type=ranged(float, 0.1, 3600.0, " s"),
        default=5.0,
        metavar="S",
        help="lockstep: end the run (exit 1) after this long without a command (default 5)",
    )
    run.set_defaults(handler=cmd_run)
    plan = commands.add_parser("plan", help="plan only; print the plan as JSON")
    plan.add_argument("scenario")
    plan.add_argument("--seed", type=seed_value, default=0)
    plan.set_defaults(handler=cmd_plan)
    suite = commands.add_parser("suite", help="run scenario files and check each against its [expect] table")
    suite.add_argument("paths", nargs="+", metavar="PATH", help="scenario files, or folders of them")
    suite.add_argument("--seeds", default="0", help="A-B or A (default 0)")
    suite.add_argument("--jobs", type=jobs_value, default=1)
    suite.add_argument("--junit", metavar="FILE", help="write JUnit XML here")
    suite.add_argument("--out", metavar="DIR", help="keep each run's folder here, DIR/<scenario>_s<seed>/")
    suite.add_argument("--rosbag", action="store_true", help="each run's ROS 2 bag too (needs --out)")
    suite.set_defaults(handler=cmd_suite)
    sweep = commands.add_parser("sweep", help="every scenario x seed x --set values, each in its own process")
    sweep.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    sweep.add_argument("--seeds", default="0", help="A-B or A (default 0)")
    sweep.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...", help="a scenario key's values")
    sweep.add_argument("--jobs", type=jobs_value, default=1)
    sweep.add_argument("--engine", choices=["local", "ray"], default="local")
    sweep.add_argument("--address", help="the Ray cluster's address (ray.init); none: a local Ray instance")
    sweep.add_argument("--out", required=True, help="the sweep's folder: results.csv, aggregate.csv, runs/")
    sweep.add_argument(
        "--record", choices=["summary", "full"], default="summary", help="per run: summary.json only, or all"
    )
    sweep.add_argument("--rosbag", action="store_true", help="each run's ROS 2 bag too, in runs/<id>/rosbag/")
    sweep.add_argument("--time-limit", type=time_limit_value, default=600.0, help="wall seconds per run (default 600)")
    sweep.set_defaults(handler=cmd_sweep)
    calibrate = commands.add_parser("calibrate", help="calibrate the scenario's camera from a ChArUco board")
    calibrate.add_argument("scenario", nargs="?", default="paper", help="a .toml path or a shipped scenario name")
    calibrate.add_argument("--out", default="camera.yaml", help="the OpenCV YAML file to write (default camera.yaml)")
    calibrate.add_argument("--seed", type=seed_value, default=0, help="draws the board's poses and the noise")
    calibrate.add_argument("--views", type=views_value, default=24, help="board poses to calibrate from (6-200)")
    calibrate.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="a scenario key (TOML value)"
    )
    calibrate.set_defaults(handler=cmd_calibrate)
    bench = commands.add_parser("bench", help="run the benchmarks and print their tables")
    bench.add_argument(
        "--only",
        choices=["planner", "camera", "loop", "controllers", "estimators", "dynamic", "rosbag", "fleet"],
        action="append",
        help="one part (repeatable)",
    )
    bench.add_argument("--quick", action="store_true", help="fewer scenarios and frames, for a smoke test")
    bench.add_argument("--json", metavar="FILE", help="also write every table as JSON (title and rows)")
    bench.add_argument("--markdown", metavar="FILE", help="also write the tables as BENCHMARKS.md is written")
    bench.set_defaults(handler=cmd_bench)
    return parser


def main(argv: list[str] | None = None, *, exiting: bool = False) -> int:
    """Entry point of the console script; the last stderr line of a failure says what went wrong. exiting: the
    process ends when this returns (the console script), so a late Ctrl-C is left to end it by the signal."""
    signal.signal(signal.SIGTERM, _on_sigterm)
    sigint = signal.getsignal(signal.SIGINT)
    if sigint is signal.default_int_handler:  # an ignored SIGINT (a shell's background job) stays ignored
        signal.signal(signal.SIGINT, _on_sigint)
    unraisable = sys.unraisablehook
    sys.unraisablehook = _signal_unraisable(unraisable)
    try:
        args = build_parser().parse_args(argv)
        handler: Callable[[argparse.Namespace], int] = args.handler
        return _guarded(handler, args)
    except CliError as error:
        return _fail(str(error), error.code)
    except KeyboardInterrupt as stop:
        # Which signal came is the handler's record: a library between it and here (Ray's waits) may raise its own
        # KeyboardInterrupt in place of the Terminated it caught.
        if isinstance(stop, Terminated) or (_SIGNALLED and _SIGNALLED[0] is Terminated):
            return _fail("terminated (SIGTERM)", EXIT_TERMINATED)
        return _fail("interrupted", EXIT_INTERRUPTED)
    finally:
        _restore_signals(sigint, exiting)
        if not exiting:  # a process that is ending keeps it through its teardown's finalisers
            sys.unraisablehook = unraisable


def _signal_unraisable(previous):
    """sys.unraisablehook while the command runs: our own signal's exception, raised by its handler inside a
    finaliser or an import's weakref callback (where Python can only report it, "Exception ignored in ..."), is
    dropped: the signal was noted (_SIGNALLED) and ends the run where it can. Anything else goes to `previous`."""

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, (Interrupted, Terminated)):
            return
        previous(unraisable)

    return hook


def _restore_signals(sigint, exiting: bool) -> None:
    """Once the outputs are whole, a late signal ends the process as the default would, not mid-teardown. A Ctrl-C
    already caught (and let go) may still be pending here: under Python's own handler it would surface as a
    KeyboardInterrupt, so a process that is ending goes straight to the default, which skips it. A signal whose
    handler is still ours when it lands in these lines (each raises once, then ignores itself) is let go: what it
    would stop is done."""
    ending = exiting and sigint is signal.default_int_handler
    for _ in range(3):  # SIGINT's and SIGTERM's handlers raise at most once each
        try:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.signal(signal.SIGINT, signal.SIG_DFL if ending else sigint)
            break
        except KeyboardInterrupt:  # Interrupted or Terminated, raised by our handler as it was replaced
            continue
    _SIGNALLED.clear()


# The module each command runs on, loaded under main's handlers before the command starts (the core alone for
# the rest).
COMMAND_MODULES = {
    "cmd_run": "sim.loop.experiment",
    "cmd_plan": "sim.loop.planning",
    "cmd_suite": "sim.experiments.suite",
    "cmd_sweep": "sim.experiments.sweep",
    "cmd_calibrate": "sim.camera.board",
    "cmd_bench": "sim.experiments.bench",
}


def _guarded(handler: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """Run a command, turning each failure the testbed knows into its line and exit code."""
    # Imported here, under main's handlers: these pull in numpy and MuJoCo, which take a while. A signal inside a
    # module's initialisation can come back as another error (an extension's "initialization failed").
    try:
        importlib.import_module(COMMAND_MODULES.get(handler.__name__, "sim.world"))  # numpy, MuJoCo, OpenCV, ...
        from planner.problem import NoPathError
        from sim.errors import BadInput, RunFailed
    except Exception as error:
        if _SIGNALLED:
            raise _SIGNALLED[0]() from None
        # The simulator could not load: most often the environment (an unknown MUJOCO_GL, a missing library).
        raise CliError(f"cannot load the simulator ({type(error).__name__}: {error})", EXIT_FAILED) from None
    if _SIGNALLED:  # the signal's exception was raised inside an import's callback, which swallows it
        raise _SIGNALLED[0]()

    try:
        return handler(args)
    except CliError:
        raise
    except BadInput as error:
        raise CliError(f"{error.prefix}{error}", EXIT_BAD_INPUT) from None
    except RunFailed as error:
        raise CliError(f"{error.prefix}{error}", EXIT_FAILED) from None
    except NoPathError as error:  # the planner's own (planner/ knows nothing of sim/)
        raise CliError(f"no path: {error}", EXIT_FAILED) from None
    except BrokenPipeError:
        raise CliError("stdout was closed", EXIT_FAILED) from None
    except MemoryError:
        raise CliError("out of memory", EXIT_FAILED) from None
    except Exception as error:  # a defect of the testbed's own: one line, and the traceback on request
        if _SIGNALLED:
            raise _SIGNALLED[0]() from None
        if os.environ.get("DIFFBOT_TRACEBACK"):
            raise
        raise CliError(
            f"internal error ({type(error).__name__}: {error}); DIFFBOT_TRACEBACK=1 shows where", EXIT_FAILED
        ) from None


def _fail(message: str, code: int) -> int:
    print(f"diffbot: {message}", file=sys.stderr)
    return code


def console() -> int:
    """The `diffbot` command: main(), then the process's end. Its outputs are whole by then, and the interpreter's
    teardown (MuJoCo's EGL display, the recording's sinks) runs exit handlers, where Python's Ctrl-C would surface as
    a KeyboardInterrupt traceback: a late Ctrl-C ends the process by the signal instead, as a late SIGTERM does.
    The current folder comes first on sys.path, as under `python -m sim.cli`: a plug-in module there is found."""
    sys.path.insert(0, os.getcwd())
    return main(exiting=True)


if __name__ == "__main__":
    sys.exit(console())
