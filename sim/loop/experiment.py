"""`sim.run`: one experiment from a scenario and a seed, in memory or into an output folder (contract's Python API)."""

import contextlib
import gc
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from sim.control.plugins import Controller, Planner
from sim.errors import BadInput
from sim.links.external import ExternalController
from sim.links.tuio import TuioStream, parse_address
from sim.loop.fleet import Fleet
from sim.loop.loops import open_loop
from sim.loop.outcome import Outcome
from sim.loop.results import FleetResult, RunResult
from sim.loop.simulation import Simulation
from sim.outputs.figure import Route, draw_routes
from sim.outputs.folder import FIGURE, INTERRUPTED_ROSBAG, RECORDING, ROSBAG, SUMMARY, OutputDir
from sim.outputs.log import TeeLog
from sim.outputs.recording import (
    EntityPaths,
    RunLog,
    close_recording,
    log_camera,
    log_plan,
    log_pso,
    log_robot_shapes,
    log_world,
    open_recording,
)
from sim.outputs.ros2 import LiveLog, Ros2Controller
from sim.outputs.rosbag import BagLog, BagWorld
from sim.outputs.rosbag import require as require_rosbags
from sim.scenario.model import Scenario


def run(
    scenario: Scenario,
    *,
    seed: int = 0,
    out: str | Path | None = None,
    planner: Planner | None = None,
    controller: Controller | None = None,
    progress: bool = False,
    record: Literal["full", "summary"] = "full",
    realtime: bool = False,
    control: str | None = None,
    control_timeout_s: float = 5.0,
    rosbag: bool = False,
    ros2: bool = False,
    ros2_control: bool = False,
) -> RunResult | FleetResult:
    """Plan and run the closed loop (a FleetResult for a scenario with [[robots]]); every option by keyword. out=None writes and prints nothing; else out/run.rrd, summary.json, plan.png,
    or summary.json alone with record="summary" (sweeps of hundreds of runs).

    Raises ScenarioError or AddressError (bad input) before anything is built or written, NoPathError or
    InvalidPathError (no path the robot may follow), OutputBusy or OutputError (the folder); Ctrl-C or SIGTERM leave
    a closed recording. realtime: the simulation is paced by the wall clock (sim time never runs ahead of it).
    With [tuio] address set, every frame that reaches the decoder is streamed as TUIO 1.1 (sim/links/tuio.py).
    control: HOST:PORT where an external controller's wheel commands are awaited (sim/links/external.py), in
    lockstep, or as they come with realtime; it replaces the scenario's controller. rosbag: also out/rosbag/, the
    run as a ROS 2 bag (sim/outputs/rosbag.py; the rosbags extra), with either `record`. ros2: the run is also a
    live ROS 2 node publishing the bag's topics as it goes ([ros2] domain_id and namespace; the ros2 extra);
    ros2_control: a ROS 2 node on /cmd_vel drives the wheels in place of the scenario's controller, in lockstep (or
    as it comes with realtime), silent for control_timeout_s ending the run."""
    if rosbag and out is None:
        raise BadInput("sim.run(rosbag=True) needs out: the bag is written in the run's folder")
    if scenario.is_fleet:
        _refuse_for_fleet(scenario, planner, controller, control, ros2_control)
    if ros2_control and not ros2:
        raise BadInput("--ros2-control needs --ros2: the commands come to the run's ROS 2 node")
    if ros2_control and control is not None:
        raise BadInput("--ros2-control and --control: one controller drives the wheels, not two")
    bag = BagLog() if rosbag else None  # a missing extra is bad input, found before anything is built
    live = LiveLog(scenario.ros2, controlled=ros2_control) if ros2 else None
    tolerance = scenario.goal_tolerance_m, scenario.goal_tolerance_deg
    commanded = Ros2Controller(live, realtime, control_timeout_s, tolerance) if ros2_control else None
    links = Links.open(scenario, control, realtime, control_timeout_s)  # addresses first: they cost nothing to check
    held: tuple[dict, list] | None = None
    recorded = out is not None and record == "full"
    rec, memory = (
        open_recording(scenario.name, seed, tuple(r.name for r in scenario.robots)) if recorded else (None, None)
    )
    log = _RunLogs.of(rec, scenario) if recorded else None
    simulation = None
    try:
        simulation = open_loop(
            scenario,
            logs=_with_ros(scenario, log, bag, live),
            planner=planner,
            controller=links.controller or commanded or controller,
            frame_sinks=links.sinks,
            realtime=realtime,
        )
        if out is None:
            with _live_run(live, scenario, simulation):
                simulation.reset(seed)
                _plan_to(live, simulation)
                outcome = _drive(simulation, progress)
            _count_live(live, outcome, simulation)
            return simulation.run_result(seed, outcome, rrd=None)
        # Everything that can be refused as bad input was checked above, before the folder is touched.
        with OutputDir(out) as folder:
            with _bag_of_run(bag, folder, scenario, simulation), _live_run(live, scenario, simulation):
                try:
                    simulation.reset(seed)
                except KeyboardInterrupt:  # Ctrl-C or SIGTERM while it plans: the folder keeps what was recorded
                    if rec is not None:
                        log.close()
                        folder.keep_interrupted(close_recording(rec, memory))
                        rec = None
                    raise
                _plan_to(bag, simulation)
                _plan_to(live, simulation)
                if log is None:
                    outcome = _drive(simulation, progress)
                else:
                    recording, rec = (rec, memory), None  # _recorded closes it, whatever ends the run
                    outcome = _recorded(scenario, simulation, folder, progress, *recording, log)
            if bag is not None:
                outcome.timing.rosbag_s += bag.seconds
            _count_live(live, outcome, simulation)
            result = simulation.run_result(seed, outcome, rrd=None if log is None else RECORDING)
            folder.write(SUMMARY, (json.dumps(result.summary, indent=2, allow_nan=False) + "\n").encode())
            folder.commit()
            # The outputs are whole: releasing the folder, the renderers and the capture process is not to be cut
            # short (a GL context half freed fails again at exit), so a Ctrl-C or SIGTERM waits until it is done.
            held = hold_signals()
            return result
    finally:
        try:
            if rec is not None:  # a run that never reached its loop: nothing of its recording is kept
                log.close()
                close_recording(rec, memory)
            links.close()
            if simulation is not None:
                simulation.close()
        finally:
            # Nothing of the run's may be freed once a held signal is let go: a handler that runs inside a finaliser
            # (the recording stream's) is swallowed there, and the run would end as if no signal had come.
            simulation = log = bag = rec = memory = recording = None
            if held is not None:
                release_signals(held)


def _refuse_for_fleet(scenario: Scenario, planner, controller, control: str | None, ros2_control: bool) -> None:
    """What a fleet's run does not take, refused before anything is built."""
    if planner is not None or controller is not None:
        raise BadInput(
            "sim.run(planner=..., controller=...) replaces one robot's; a scenario with [[robots]] names each "
            'robot\'s own: planner = {kind = "..."} in its table'
        )
    if control is not None:
        raise BadInput("--control: an external controller drives one robot, and this scenario has [[robots]]")
    if ros2_control:
        raise BadInput(
            f"--ros2-control: a ROS 2 node on /cmd_vel drives one robot, and {scenario.name!r} has [[robots]]"
        )


def check_rosbag(scenario: Scenario) -> None:
    """BadInput unless this scenario's runs can be written as a ROS 2 bag (the rosbags extra installed): what
    `--rosbag` on a run, a suite or a sweep checks before any run starts."""
    require_rosbags()


@dataclass(frozen=True)
class _RunLogs:
    """A run's recording: a RunLog a robot on one stream (a robot alone's under the contract's entities, each of a
    fleet's under its own), closed together."""

    logs: tuple[RunLog, ...]

    @classmethod
    def of(cls, rec, scenario: Scenario) -> "_RunLogs":
        c = scenario.camera
        return cls(
            tuple(
                RunLog(rec, jpeg_quality=c.jpeg_quality, raw_images=c.raw_images, tag_id=m.tag_id, robot=m.name)
                for m in scenario.members
            )
        )

    def close(self) -> None:
        for log in self.logs:
            log.close()


def _with_ros(scenario: Scenario, log: _RunLogs | None, bag: BagLog | None, live: LiveLog | None) -> tuple | None:
    """Each robot's log, in the fleet's order: its recording's, with its part of the ROS 2 bag and of the live ROS 2
    node (under its name in a fleet); None with none of them."""
    ros = [part for part in (bag, live) if part is not None]
    if not ros:
        return None if log is None else log.logs
    logs = []
    for i, member in enumerate(scenario.members):
        parts = ([] if log is None else [log.logs[i]]) + [part.robot(member.name) for part in ros]
        logs.append(parts[0] if len(parts) == 1 else TeeLog(*parts))
    return tuple(logs)


def _plan_to(ros: BagLog | None, simulation: Simulation | Fleet) -> None:
    """Each robot's first plan, at t = 0, to the bag or the live node."""
    if ros is not None:
        for view, plan in zip(ros.robots, simulation.plans):
            view.plan(0.0, plan.path)


@contextlib.contextmanager
def _live_run(live: LiveLog | None, scenario: Scenario, simulation: Simulation | Fleet):
    """The live ROS 2 node, if asked, around the run's plan and loop: started with what never changes, and closed
    (everything queued published) however they end."""
    if live is None:
        yield
        return
    live.goal_sinks = {member.name: simulation.goal_sink(member.name) for member in scenario.members}
    live.open(bag_world(scenario, simulation))
    try:
        if live.controller is not None:
            live.controller.attach()
        yield
    finally:
        live.close()


def _count_live(live: LiveLog | None, outcome, simulation: Simulation | Fleet) -> None:
    """What the live node published and the goals it took, into the outcome (summary.json's `ros2`), and its wall
    time on the loop's."""
    if live is not None:
        taken, refused = simulation.goals
        outcome.ros2 = {**live.report(), "goals": taken, "goals_refused": refused}
        outcome.timing.rosbag_s += live.seconds


@dataclass
class Links:
    """The run's links to other processes: an external controller in place of the scenario's, and the TUIO stream.
    Each is a frame sink of the loop's; their addresses are parsed and bound when they open."""

    controller: ExternalController | None
    sinks: tuple

    @classmethod
    def open(cls, scenario: Scenario, control: str | None, realtime: bool, timeout_s: float) -> "Links":
        sinks = []
        try:
            external = None
            if control is not None:
                external = ExternalController(control, realtime, timeout_s)
                sinks.append(external)
            if scenario.tuio.address:
                address = parse_address(scenario.tuio.address, "--tuio")
                sinks.append(TuioStream(address, scenario.camera.width, scenario.camera.height, scenario.tuio.source))
        except BaseException:
            for sink in sinks:
                sink.close()
            raise
        return cls(controller=external, sinks=tuple(sinks))

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()


# What a committed run's clean-up holds back.
HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def hold_signals() -> tuple[dict, list] | None:
    """Hold HELD_SIGNALS back: each is noted, not handled, until release_signals. Python runs its handlers in the
    main thread only (blocking the signals there would not do: the kernel hands a process's signal to any of its
    threads, the recording's among them); None off it."""
    if threading.current_thread() is not threading.main_thread():
        return None
    arrived: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: arrived.append(signum)) for sig in HELD_SIGNALS}
    return previous, arrived


def release_signals(held: tuple[dict, list]) -> None:
    """Put the handlers back, then deliver the first signal held back to them, as if it came now."""
    previous, arrived = held
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    if arrived:
        signal.raise_signal(arrived[0])


@contextlib.contextmanager
def _bag_of_run(bag: BagLog | None, folder: OutputDir, scenario: Scenario, simulation: Simulation | Fleet):
    """The run's ROS 2 bag, if asked, around its plan and its loop: opened in the folder; closed whole when they
    end; on Ctrl-C or SIGTERM closed (its index and metadata written) and kept as rosbag.interrupted/; on an error
    let go (the folder removes it)."""
    if bag is None:
        yield
        return
    bag.open(folder.temporary_folder(ROSBAG), bag_world(scenario, simulation), shown=folder.path / ROSBAG)
    try:
        yield
    except KeyboardInterrupt:
        bag.close()
        folder.keep_interrupted_folder(ROSBAG, INTERRUPTED_ROSBAG)
        raise
    except BaseException:
        bag.abort()
        raise
    bag.close()


def _recorded(
    scenario: Scenario, simulation: Simulation | Fleet, folder: OutputDir, progress: bool, rec, memory, log: _RunLogs
) -> Outcome:
    """The run with its recording (opened by the caller, closed here) and figure written to the folder, pending its
    commit."""
    interrupted = False
    try:
        _log_static(rec, scenario, simulation)
        outcome = _drive(simulation, progress)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the recording so far is kept, under a name that says so
        interrupted = True
        raise
    finally:
        # Whatever ended the run (done, an error, Ctrl-C, SIGTERM): send what is buffered, write the footer. A run
        # that failed (a bag it could not write, say) keeps nothing: its error is what it leaves.
        log.close()
        recording = close_recording(rec, memory)
        if interrupted:
            folder.keep_interrupted(recording)
    folder.write(RECORDING, recording)
    if outcome.last_frame is not None:
        folder.write(
            FIGURE, draw_routes(outcome.last_frame, simulation.pinhole, _routes(scenario, simulation, outcome))
        )
    return outcome


def _routes(scenario: Scenario, simulation: Simulation | Fleet, outcome) -> list[Route]:
    """What plan.png draws: each robot's plan and drive."""
    return [
        Route(plan.path, own.driven, m.start, m.goal, m.name)
        for m, plan, own in zip(scenario.members, simulation.plans, outcome.robot_outcomes)
    ]


def _drive(simulation: Simulation | Fleet, progress: bool) -> Outcome:
    """Step until done, with a one-line progress report on stderr if asked.

    Python's cyclic garbage collector is paused meanwhile: the loop's objects are freed by reference counting (a
    `paper_ideal` loop leaves no cycle for it to find), and its passes over the run's growing records cost the loop
    3 % (A/B in one process: 1.015 s against 0.980 s).
    """
    collecting = gc.isenabled()
    gc.disable()
    try:
        started = last = time.perf_counter()
        while not simulation.done:
            simulation.step()
            if progress and time.perf_counter() - last > 0.5:
                last = time.perf_counter()
                t = simulation.data.time
                sys.stderr.write(f"\r  sim {t:6.2f} s  {t / (last - started):5.1f}x real time")
                sys.stderr.flush()
        if progress:
            sys.stderr.write("\r" + " " * 60 + "\r")
        return simulation.result()
    finally:
        if collecting:
            gc.enable()


def bag_world(scenario: Scenario, simulation: Simulation | Fleet) -> BagWorld:
    """What the run's bag states once: the decoder's camera, the wheels, the obstacles."""
    camera, robot = simulation.decoder_camera.model, simulation.robot
    rows = np.flatnonzero([not o.dynamic for o in scenario.obstacles])
    fixed = np.array([[o.x, o.y, o.radius] for o in scenario.obstacles if not o.dynamic]).reshape(-1, 3)
    return BagWorld(
        K=camera.K,
        distortion=camera.distortion,
        width=camera.width,
        height=camera.height,
        rotation=camera.rotation,
        position=camera.position,
        wheel_radius=robot.wheel_radius,
        half_track=robot.half_track,
        obstacles=fixed,
        obstacle_rows=rows,
        obstacle_height=scenario.sim.obstacle_height,
    )


def _log_static(rec, scenario: Scenario, simulation: Simulation | Fleet) -> None:
    """What does not change over the run: the arena, the obstacles, the plan, the PSO history, the camera; in a fleet
    each robot's plan, history and shapes under its own entities."""
    obstacles = np.array([[o.x, o.y, o.radius] for o in scenario.obstacles if not o.dynamic]).reshape(-1, 3)
    log_world(rec, scenario.arena_size, obstacles, scenario.sim.obstacle_height)
    for member, robot_plan in zip(scenario.members, simulation.plans):
        name, start, goal = member.name, member.start, member.goal
        paths = EntityPaths.of(name)
        log_plan(
            rec,
            robot_plan.path,
            np.array([start.x, start.y]),
            np.array([goal.x, goal.y]),
            static=not scenario.dynamic and name is None,
            entity=paths.plan,
        )
        if robot_plan.swarm is not None and len(robot_plan.cost_history):
            log_pso(
                rec,
                robot_plan.cost_history,
                robot_plan.swarm,
                paths.pso,
            )
        log_robot_shapes(rec, scenario.robot.tag.plate_side_m, paths.robot)
    p = simulation.pinhole
    log_camera(rec, p.K, p.width, p.height, p.rotation, p.position)
