"""The closed loop of one robot as a stepping object: physics and the wheel PI at the model step, the controller at
its rate, camera frames at the camera rate, the decoded tag pose and wheel odometry in the estimate the controller
sees.

`Simulation(scenario)` builds the world once; `reset(seed)` plans and starts a run; `step()` advances one control
period; `done` says the run has ended; `result()` gives what it measured. Ground truth is read only for scoring and
logging: the planner sees the problem, the controller sees the estimate. The robot's loop is a lane
(sim/loop/lane.py), stepped by the stepper a fleet's robots share (sim/loop/stepper.py).
"""

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from planner.pso_planner import Plan
from sim.camera.detector import TagDetector
from sim.control.plugins import Controller, FrameSink, Planner
from sim.loop.lane import Lane, Seat
from sim.loop.outcome import Outcome, Status
from sim.loop.results import RunResult
from sim.loop.stepper import Stepper, merged
from sim.loop.summary import summarise
from sim.loop.transport import InlineCapture
from sim.outputs.log import Log
from sim.scenario.model import Scenario, ScenarioError
from sim.world.build import build_model
from sim.world.config import Pose
from sim.world.robot import robot_params
from sim.world.state import true_pose


@dataclass(frozen=True)
class Progress:
    """A run's state now: sim time (s), MuJoCo's pose (x, y, theta), its status (None while it runs), the path in
    force (n, 2) and the first plan's length (m), frames taken and decoded, the true cross-track RMS (m) and the
    smallest clearance (m) so far (None before there is one)."""

    t: float
    true_pose: np.ndarray
    status: Status | None
    path: np.ndarray
    plan_length_m: float
    frames: int
    detected: int
    cross_track_rms_m: float | None
    min_clearance_m: float | None


class Simulation(Stepper):
    """One scenario's world, run after run: reset(seed), then step() until done, then result()."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        planner: Planner | None = None,
        controller: Controller | None = None,
        log: Log | None = None,
        frame_sinks: Sequence[FrameSink] = (),
        realtime: bool = False,
        inline_capture: bool = False,
    ) -> None:
        """planner, controller: objects in place of the scenario's `kind`s; log: the run's recording (the caller opens
        and closes it); frame_sinks: observers of each frame as it reaches the estimator (the TUIO stream, an
        external controller); realtime: paced by the wall clock; inline_capture: every frame captured on this
        thread even where the camera's latency would put it in a process of its own (the same numbers: one core)."""
        if scenario.is_fleet:
            raise ScenarioError(
                f"{scenario.source}: robots: a scenario with [[robots]] runs as a fleet: sim.Fleet, or sim.run"
            )
        self.scenario = scenario
        self.model = build_model(scenario.world)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.robot = robot_params(self.model)
        self.lane = Lane(
            scenario,
            Seat(self.model, self.data, self.robot),
            planner=planner,
            controller=controller,
            log=log,
            frame_sinks=frame_sinks,
            inline_capture=inline_capture,
        )
        self.lanes = (self.lane,)
        self.movers = None if self.lane.moving is None else self.lane.moving.movers
        self.realtime = realtime
        self.start_stepper(scenario.controller.rate_hz)
        lane = self.lane
        self.ids, self.camera, self.capture, self.motors = lane.ids, lane.camera, lane.capture, lane.motors
        self.pinhole, self.decoder_camera = lane.frames.pinhole, lane.decoder_camera
        self.max_wheel_speed, self.log = lane.max_wheel_speed, lane.log

    def reset(self, seed: int = 0) -> Plan:
        """Plan from this seed and put the robot back on its start; raises NoPathError or InvalidPathError."""
        self.reset_world()
        return self.lane.reset(seed)

    @property
    def done(self) -> bool:
        return self.lane.state is not None and not self.lane.running

    @property
    def plan(self) -> Plan | None:
        return self.lane.plan

    @property
    def path(self) -> np.ndarray | None:
        """The path in force: the plan's, then each replan's."""
        return self.lane.path

    @property
    def timeout(self) -> float:
        """The sim time (s) at which the run times out: its base and its path's share, grown for a replan's path."""
        return self.lane.timeout

    @property
    def estimator(self):
        return self.lane.estimator

    @property
    def recording(self) -> bool:
        """Whether a recording takes the run (the log is not the NullLog)."""
        return self.lane.recording

    @property
    def detector(self) -> TagDetector:
        """The loop's tag decoder, when it captures inline (between steps only)."""
        if not isinstance(self.capture, InlineCapture):
            raise AttributeError("the decoder runs in the capture's process")
        return self.capture.capture.detector

    def set_goal(self, x: float, y: float, theta: float) -> None:
        """A new goal (m, m, rad), from any thread: at the next control step the robot replans to it from its
        estimate, and the run is judged against it (a goal outside the arena or within an obstacle's clearance is
        refused, and said in the run's events)."""
        self.lane.set_goal(Pose(x=float(x), y=float(y), theta=float(theta)))

    def goal_sink(self, robot: None = None):
        """Where the robot's new goals go (a fleet's takes its robot's name): set_goal."""
        return self.set_goal

    @property
    def goals(self) -> tuple[int, int]:
        """New goals taken and refused so far."""
        return self.lane.goals, self.lane.goals_refused

    def lane_ended(self, i: int) -> None:
        """A robot alone ends its run where it is: nothing is stepped after."""

    def observe(self) -> np.ndarray | None:
        """The estimate (x, y, theta) the controller will be given at the next step(), as it will be given it: the
        frame due now captured, every pose due delivered, odometry to now (None before the first decoded frame).
        The next step() then finds nothing left to do before it asks the controller, so its numbers are those of a
        run never observed."""
        lane = self.lane
        if lane.state is None:
            raise RuntimeError("Simulation.observe() before reset(seed): there is no run to observe")
        if lane.running:
            lane.frames.arrivals()
            lane.frames.deliver()
        return lane.estimator.odometry(self.data.time, lane.encoder_angles())

    def progress(self) -> Progress:
        """Where the run stands now, as a caller outside the loop may read it (the Gym env's info)."""
        lane = self.lane
        st = lane.state
        if st is None:
            raise RuntimeError("Simulation.progress() before reset(seed): there is no run")
        cross = np.abs(np.array(st.cross_track)) if st.cross_track else np.zeros(0)
        return Progress(
            t=float(self.data.time),
            true_pose=true_pose(self.data, lane.ids),
            status=st.status,
            path=lane.path,
            plan_length_m=float(lane.plan.length),
            frames=lane.frames.frames,
            detected=lane.frames.detected,
            cross_track_rms_m=float(np.sqrt(np.mean(cross**2))) if len(cross) else None,
            min_clearance_m=None if math.isinf(lane.clearance.smallest) else float(lane.clearance.smallest),
        )

    def conclude(self) -> Status | None:
        """The testbed's verdict now for a run whose controller never says it is done (a learning agent's): "goal
        reached" once the robot has stopped within the goal's tolerance; the run's status, None while it runs."""
        lane = self.lane
        if lane.running and lane.stopped() and lane.judge() is Status.GOAL_REACHED:
            lane.end(Status.GOAL_REACHED)
        return None if lane.state is None else lane.state.status

    def result(self) -> Outcome:
        """What the run measured; the first call also sends what the log still buffers."""
        if self.lane.state is None:
            raise RuntimeError("Simulation.result() before reset(seed): there is no run to report")
        closed, t0 = self.lane.state.closed, time.perf_counter()
        outcome = self.lane.result()
        if not closed:  # what the log still buffered was sent in this call
            self.wall_s += time.perf_counter() - t0
        return replace(outcome, wall_time_s=self.wall_s, timing=merged([outcome.timing, self.timing]))

    @property
    def plans(self) -> list[Plan]:
        """The run's plan, as a fleet gives one a robot (scenario.members' order)."""
        return [self.lane.plan]

    def run_result(self, seed: int, outcome: Outcome, rrd: str | None) -> RunResult:
        """The run's result and summary.json's dict (rrd: the recording's file name, if one was written)."""
        scenario = self.lane.scenario  # with the goal it was last given
        return RunResult(summarise(scenario, seed, self.lane.plan, outcome, rrd=rrd), self.lane.plan, outcome)

    def close(self) -> None:
        """Free the renderers' GL contexts and stop the capture's process, if it has one."""
        self.lane.close()

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
