"""Several robots under one camera: one world, one camera, a lane of the loop per robot (sim/loop/lane.py), and how
they keep out of one another's way (sim/loop/coordination.py).

Each robot's lane has its own estimator, controller, wheel PIs, encoders, plan and tag decoder, on the world the
fleet shares: the fleet is the stepper (sim/loop/stepper.py) with a lane per robot, the physics stepped once for
all. Each lane reads its own window of the camera's frame at each instant, and searches the whole frame when its
tag is lost. A robot whose run ends stops where it is while the others go on; a contact ends the fleet's run.
"""

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import partial

import mujoco
import numpy as np

from planner.problem import NoPathError
from planner.pso_planner import Plan
from sim.camera.render import OverheadCamera
from sim.control.plugins import FrameSink, PluginError, PluginFailed
from sim.loop.coordination import Coordination, footprint_gap
from sim.loop.lane import Lane, Seat
from sim.loop.outcome import FleetOutcome, Status
from sim.loop.planning import InvalidPathError, inflation
from sim.loop.results import FleetResult, RunResult
from sim.loop.stepper import Stepper, merged
from sim.loop.summary import summarise_fleet
from sim.outputs.recording import RunLog
from sim.scenario.model import Scenario, ScenarioError, robot_prefix
from sim.scenario.validate import check_clearance, check_fleet
from sim.world.build import build_model, robots_touch_sensors
from sim.world.config import Pose
from sim.world.robot import robot_params
from sim.world.state import true_pose


class Fleet(Stepper):
    """A scenario's robots ([[robots]]) in one world under one camera: reset(seed), step() until done, result()."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        logs: Sequence[RunLog] | None = None,
        frame_sinks: Sequence[FrameSink] = (),
        realtime: bool = False,
    ) -> None:
        """logs: each robot's recording (RunLog(rec, robot=name)), in the fleet's order, or None; frame_sinks:
        observers of each frame with every tag decoded in it (the TUIO stream); realtime: paced by the wall clock."""
        if not scenario.is_fleet:
            raise ScenarioError(f"{scenario.source}: robots: a fleet needs [[robots]] tables")
        self.scenario = scenario
        self.names = [r.name for r in scenario.robots]
        self.model = build_model(scenario.world)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.robot = robot_params(self.model)
        radius = self.robot.circumscribed_radius
        check_fleet(scenario, radius, inflation(self.robot, scenario.planner))
        for i in range(len(self.names)):
            lane = scenario.lane(i)
            check_clearance(lane, inflation(self.robot, lane.planner), radius, where=f"robots[{i}].")
        self.realtime = realtime
        self.gather = _FrameGather(tuple(frame_sinks))
        self.pairs = robots_touch_sensors(self.model)
        self.lanes: list[Lane] = []
        starts = [np.array([r.start.x, r.start.y, r.start.theta]) for r in scenario.robots]
        self.coordination = Coordination(self.lanes, starts, scenario.fleet.coordination == "prioritized", radius)
        # One renderer (one GL context) for every lane's capture, on a scratch state of its own.
        self.renderer = OverheadCamera(self.model, self.data, scenario.camera)
        try:
            for i, r in enumerate(scenario.robots):
                seat = Seat(
                    model=self.model,
                    data=self.data,
                    robot=self.robot,
                    index=i,
                    prefix=robot_prefix(i, r.name),
                    others=partial(self.coordination.others, i),
                    records_frames=i == 0,
                    others_prefixes=tuple(robot_prefix(j, o.name) for j, o in enumerate(scenario.robots) if j != i),
                    renderer=self.renderer,
                )
                try:
                    lane = Lane(
                        scenario.lane(i),
                        seat,
                        log=logs[i] if logs else None,
                        frame_sinks=(self.gather.sink(),) if frame_sinks else (),
                    )
                except PluginError as error:  # whose planner or controller names nothing usable
                    raise PluginError(f"robots[{i}] ({r.name!r}): {error}") from None
                self.lanes.append(lane)
        except BaseException:
            self.close()
            raise
        # The fleet's own series (the gap between the two closest robots) go on the first robot's recording.
        self.log = logs[0] if logs else None
        self.movers = self.lanes[0].moving.movers
        self.start_stepper(scenario.controller.rate_hz)
        self.state: _FleetState | None = None

    @property
    def pinhole(self):
        """The camera as the scoring and the figure see it (the first lane's; they share it)."""
        return self.lanes[0].frames.pinhole

    @property
    def decoder_camera(self):
        return self.lanes[0].decoder_camera

    def reset(self, seed: int = 0) -> dict[str, Plan]:
        """Plan every robot from this seed, in the fleet's order, and put each on its start; raises NoPathError or
        InvalidPathError for the first robot with no path."""
        self.reset_world()
        self.state = _FleetState(finished=[None] * len(self.lanes))
        self.coordination.reset()
        plans = {}
        for i, lane in enumerate(self.lanes):
            try:
                plans[self.names[i]] = lane.reset(seed)
            except (NoPathError, InvalidPathError, PluginFailed) as error:  # which robot found none, and why
                raise type(error)(f"robots[{i}] ({self.names[i]!r}): {error}") from None
            self.coordination.ready = i + 1
        self.state.min_separation = self._separation(math.inf)
        return plans

    @property
    def done(self) -> bool:
        return self.state is not None and self.state.status is not None

    def lane_ended(self, i: int) -> None:
        """Robot i is done (its verdict is in its lane): it stops where it is, its wheels held at rest."""
        self.state.finished[i] = float(self.data.time)
        self.lanes[i].park()

    def contacts(self) -> list[int]:
        """The robots touching one another."""
        sensors = self.data.sensordata
        return [i for pair, address in self.pairs.items() if sensors.item(address) > 0 for i in pair]

    def collision(self, robots: list[int]) -> None:
        """A contact ends the fleet's run: the robots in it collided, those still running are halted."""
        st = self.state
        for i, lane in enumerate(self.lanes):
            if i in robots:
                lane.collided()
            elif lane.running:
                lane.end(Status.HALTED, f"the run ended on {', '.join(self.names[j] for j in robots)}'s collision")
            if st.finished[i] is None:
                st.finished[i] = float(self.data.time)
        st.status = Status.COLLISION
        st.min_separation = min(self._separation(st.min_separation), 0.0) if len(self.lanes) > 1 else st.min_separation

    def physics_stepped(self, k: int) -> None:
        """The gap between the two closest robots, sampled at each control period's first physics step."""
        if k == 0:
            self.state.min_separation = self._separation(self.state.min_separation, log=True)

    def period_ended(self) -> None:
        """Every frame decoded this period to the frame sinks; the fleet's verdict once every robot is done."""
        st, lanes = self.state, self.lanes
        self.gather.send()
        if st.status is None and all(t is not None for t in st.finished):
            reached = all(lane.state.status is Status.GOAL_REACHED for lane in lanes)
            st.status = (
                Status.GOAL_REACHED
                if reached
                else next(lane.state.status for lane in lanes if lane.state.status is not Status.GOAL_REACHED)
            )

    def result(self) -> FleetOutcome:
        """What the run measured, robot by robot and as a fleet."""
        st = self.state
        if st is None:
            raise RuntimeError("Fleet.result() before reset(seed): there is no run to report")
        t0 = time.perf_counter()
        outcomes = {}
        for i, lane in enumerate(self.lanes):
            outcome = lane.result()
            ended = st.finished[i] if st.finished[i] is not None else float(self.data.time)
            outcomes[self.names[i]] = replace(outcome, sim_time_s=ended)
        self.wall_s += time.perf_counter() - t0
        outcomes = {name: replace(o, wall_time_s=self.wall_s) for name, o in outcomes.items()}
        reached = all(o.reached_goal for o in outcomes.values())
        return FleetOutcome(
            robots=outcomes,
            status=st.status or "interrupted",
            min_separation=st.min_separation,
            makespan_s=max(st.finished) if reached and all(t is not None for t in st.finished) else None,
            sim_time_s=float(self.data.time),
            wall_time_s=self.wall_s,
            timing=merged([self.timing, *(o.timing for o in outcomes.values())]),
            last_frame=outcomes[self.names[0]].last_frame,
        )

    @property
    def plans(self) -> list[Plan]:
        """Each robot's plan, in the fleet's order (scenario.members')."""
        return [lane.plan for lane in self.lanes]

    def set_goal(self, robot: str, x: float, y: float, theta: float) -> None:
        """A new goal (m, m, rad) for the robot of that name, from any thread, as Simulation.set_goal takes one."""
        self.lanes[self.names.index(robot)].set_goal(Pose(x=float(x), y=float(y), theta=float(theta)))

    def goal_sink(self, robot: str):
        """Where the named robot's new goals go: set_goal(x, y, theta) for it."""
        return partial(self.set_goal, robot)

    @property
    def goals(self) -> tuple[int, int]:
        """New goals taken and refused so far, by all the robots."""
        return sum(lane.goals for lane in self.lanes), sum(lane.goals_refused for lane in self.lanes)

    def run_result(self, seed: int, outcome: FleetOutcome, rrd: str | None) -> FleetResult:
        """The run's result and summary.json's dict, with each robot's own (rrd: the recording's file name)."""
        plans = dict(zip(self.names, self.plans))
        lanes = [lane.scenario for lane in self.lanes]  # with the goals they were last given
        summary = summarise_fleet(self.scenario, seed, plans, outcome, rrd=rrd, lanes=lanes)
        robots = {
            name: RunResult(part, plans[name], outcome.robots[name])
            for name, part in zip(self.names, summary["robots"])
        }
        return FleetResult(summary, robots, outcome)

    def close(self) -> None:
        """Free every lane's renderers, and the one their captures share."""
        try:
            for lane in self.lanes:
                lane.close()
        finally:
            self.renderer.close()

    def __enter__(self) -> "Fleet":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _separation(self, smallest: float, log: bool = False) -> float:
        """The smallest true gap between two robots' footprints yet: as it stands now, or `smallest` if that is
        less (log: the gap of the two closest now goes to the recording, /fleet/separation)."""
        if len(self.lanes) < 2:
            return smallest
        poses = [true_pose(self.data, lane.ids) for lane in self.lanes]
        reach = 2 * self.robot.circumscribed_radius
        closest = (math.inf, 0, 0)
        for j in range(len(poses)):
            for i in range(j):
                bound = math.hypot(poses[i][0] - poses[j][0], poses[i][1] - poses[j][1]) - reach
                closest = min(closest, (bound, i, j))
                if bound < smallest:  # the circles' gap bounds the footprints' from below
                    smallest = min(smallest, footprint_gap(self.robot.footprint, poses[i], poses[j]))
        if log and self.log is not None:
            _, i, j = closest
            gap = footprint_gap(self.robot.footprint, poses[i], poses[j])
            self.log.separation(self.lanes[0].state.step, float(self.data.time), gap)
        return smallest


class _FrameGather:
    """The frame sinks of a fleet: each lane hands over the tags it decoded in a frame; once a step, every frame
    whole (all tags found in it) goes to each sink, in the order of exposure."""

    def __init__(self, sinks: tuple[FrameSink, ...]) -> None:
        self.sinks = sinks
        self.frames: dict[float, dict[int, np.ndarray]] = {}

    def sink(self) -> "_LaneSink":
        return _LaneSink(self)

    def add(self, exposed: float, tags: dict[int, np.ndarray]) -> None:
        self.frames.setdefault(exposed, {}).update(tags)

    def send(self) -> None:
        if not self.frames:
            return
        frames, self.frames = self.frames, {}
        for exposed in sorted(frames):
            for sink in self.sinks:
                sink.frame(exposed, frames[exposed])


@dataclass
class _LaneSink:
    """One lane's frame sink: what it decoded, to the fleet's gather."""

    gather: _FrameGather

    def frame(self, exposed: float, tags: dict[int, np.ndarray]) -> None:
        self.gather.add(exposed, tags)


@dataclass
class _FleetState:
    """What changes over one fleet run."""

    finished: list  # sim time each robot was done (None: still running)
    status: Status | None = None
    min_separation: float = math.inf
