"""Several robots under one camera: one world, one camera, a lane of the loop per robot, and how they keep out of
one another's way.

Each robot's lane is a Simulation of its own (its estimator, controller, wheel PIs, encoders, plan and tag decoder)
on the world the fleet shares: the fleet steps the physics once for all, and in each physics step calls every
lane's phases in the fleet's order. Each lane reads its own window of the camera's frame at each instant, and
searches the whole frame when its tag is lost.

How the robots keep apart ([fleet] coordination), with the machinery of a world that moves (sim/loop/replanning.py):
each robot's planner, path checks and safety layer see the others as moving obstacles, as the camera sees them (each
one's estimate and its speed), their footprints' circumscribed circles.

- "prioritized": the robots plan in turn, in the file's order, each around the space-time paths of those before it
  (where each will be along its path, at cruise speed, over the prediction horizon) and around those after it only
  where they stand still; it yields to those before it (its safety layer stops it for them), and they do not yield
  to it while it moves.
- "replan": every robot plans around every other, each swept at its velocity, and replans when one cuts its path.

Ties: a robot stops for another listed before it, and for any robot that stands still (done, held, or slower than
STATIONARY_SPEED); never for one listed after it that is moving, which must stop for it. So of two robots in each
other's way the later one waits, and the earlier plans round it when it stands: no two robots hold for each other.
"""

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import partial

import mujoco
import numpy as np

from planner.geometry import segment_point_distance
from planner.problem import NoPathError
from planner.pso_planner import Plan
from sim.camera.render import OverheadCamera
from sim.control.path import path_errors
from sim.control.plugins import FrameSink, PluginError, PluginFailed
from sim.loop.outcome import Outcome, Status, Timing
from sim.loop.planning import InvalidPathError, inflation
from sim.loop.replanning import PREDICTION_HORIZON_S, Others
from sim.loop.simulation import Lane, Simulation
from sim.outputs.recording import RunLog
from sim.scenario.model import Scenario, ScenarioError, robot_prefix
from sim.scenario.validate import check_clearance, check_fleet
from sim.world.build import build_model, robots_touch_sensors
from sim.world.robot import robot_params
from sim.world.state import true_pose

# A robot slower than this (m/s, its estimate's) stands still: the others plan round where it is, and stop for it.
STATIONARY_SPEED = 0.02
# Points along a robot's track (where its path takes it over the prediction horizon) that the others plan round.
TRACK_POINTS = 8


@dataclass
class FleetOutcome:
    """What a fleet's run measured: each robot's Outcome (by name, in the fleet's order), and the fleet's own."""

    robots: dict[str, Outcome]
    status: Status  # GOAL_REACHED (every robot), COLLISION (any contact), or the first robot's status otherwise
    min_separation: float  # smallest true gap (m) between two robots' footprints; negative on contact
    makespan_s: float | None  # sim time when the last robot was done on its goal; None unless every one reached it
    sim_time_s: float
    wall_time_s: float
    timing: Timing
    last_frame: np.ndarray | None

    @property
    def reached_goal(self) -> bool:
        return all(o.reached_goal for o in self.robots.values())

    @property
    def collision(self) -> bool:
        return any(o.collision for o in self.robots.values())


class Fleet:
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
        self.prioritized = scenario.fleet.coordination == "prioritized"
        self.realtime = realtime
        self.gather = _FrameGather(tuple(frame_sinks))
        self.pairs = robots_touch_sensors(self.model)
        self.lanes: list[Simulation] = []
        # One renderer (one GL context) for every lane's capture, on a scratch state of its own.
        self.renderer = OverheadCamera(self.model, self.data, scenario.camera)
        try:
            for i, r in enumerate(scenario.robots):
                lane = Lane(
                    model=self.model,
                    data=self.data,
                    robot=self.robot,
                    index=i,
                    prefix=robot_prefix(i, r.name),
                    others=partial(self._others, i),
                    records_frames=i == 0,
                    others_prefixes=tuple(robot_prefix(j, o.name) for j, o in enumerate(scenario.robots) if j != i),
                    renderer=self.renderer,
                )
                try:
                    simulation = Simulation(
                        scenario.lane(i),
                        log=logs[i] if logs else None,
                        frame_sinks=(self.gather.sink(),) if frame_sinks else (),
                        lane=lane,
                    )
                except PluginError as error:  # whose planner or controller names nothing usable
                    raise PluginError(f"robots[{i}] ({r.name!r}): {error}") from None
                self.lanes.append(simulation)
        except BaseException:
            self.close()
            raise
        # The fleet's own series (the gap between the two closest robots) go on the first robot's recording.
        self.log = logs[0] if logs else None
        self.movers = self.lanes[0].moving.movers
        self.control_every = self.lanes[0].control_every
        self.state: _FleetState | None = None

    @property
    def pinhole(self):
        """The camera as the scoring and the figure see it (the first lane's; they share it)."""
        return self.lanes[0].pinhole

    @property
    def decoder_camera(self):
        return self.lanes[0].decoder_camera

    def reset(self, seed: int = 0) -> dict[str, Plan]:
        """Plan every robot from this seed, in the fleet's order, and put each on its start; raises NoPathError or
        InvalidPathError for the first robot with no path."""
        mujoco.mj_resetData(self.model, self.data)
        if self.movers.any:
            self.data.mocap_pos[:] = self.movers.mocap(0.0)
        mujoco.mj_forward(self.model, self.data)
        self.state = _FleetState(finished=[None] * len(self.lanes))
        plans = {}
        for i, lane in enumerate(self.lanes):
            try:
                plans[self.names[i]] = lane.reset(seed)
            except (NoPathError, InvalidPathError, PluginFailed) as error:  # which robot found none, and why
                raise type(error)(f"robots[{i}] ({self.names[i]!r}): {error}") from None
            self.state.ready = i + 1
        self.state.min_separation = self._separation(math.inf)
        return plans

    @property
    def done(self) -> bool:
        return self.state is not None and self.state.status is not None

    def step(self) -> None:
        """One control period of every robot: each one's controller on its estimate, then the shared physics (and
        each one's frames) until the next."""
        st, d = self.state, self.data
        if st is None:
            raise RuntimeError(
                "Fleet.step() before reset(seed): reset plans the run and puts the robots on their starts"
            )
        if st.status is not None:
            return
        started = time.perf_counter()
        movers = self.lanes[0]._mover_steps() if self.movers.any else None
        lanes = self.lanes
        for k in range(self.control_every):
            for i, lane in enumerate(lanes):
                if st.finished[i] is not None:
                    lane._arrivals()  # a robot that is done is still seen by the camera: the others know where
                elif not lane._begin_physics_step(k):
                    self._finish(i)
            if movers is not None:
                d.mocap_pos[:] = movers[k]
            for lane in lanes:
                lane._drive_wheels()
            t0 = time.perf_counter()
            mujoco.mj_step(self.model, d)
            st.timing.physics_s += time.perf_counter() - t0
            touched = [i for i, lane in enumerate(lanes) if lane._after_physics_step()]
            sensors = self.data.sensordata
            touched += [i for pair, address in self.pairs.items() if sensors.item(address) > 0 for i in pair]
            if touched:
                self._collision(sorted(set(touched)))
                break
            if k == 0:
                st.min_separation = self._separation(st.min_separation, log=True)
        for i, lane in enumerate(lanes):
            if st.finished[i] is None:
                lane._end_period()
                if lane.done:
                    self._finish(i)
            else:
                lane._deliver()
        self.gather.send()
        if st.status is None and all(t is not None for t in st.finished):
            reached = all(lane.state.status is Status.GOAL_REACHED for lane in lanes)
            st.status = (
                Status.GOAL_REACHED
                if reached
                else next(lane.state.status for lane in lanes if lane.state.status is not Status.GOAL_REACHED)
            )
        if self.realtime:
            ahead = d.time - (st.wall_s + time.perf_counter() - started)
            if ahead > 0:
                time.sleep(ahead)
        st.wall_s += time.perf_counter() - started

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
        st.wall_s += time.perf_counter() - t0
        timing = Timing(**vars(st.timing))
        for outcome in outcomes.values():
            for key, value in vars(outcome.timing).items():
                setattr(timing, key, getattr(timing, key) + value)
        reached = all(o.reached_goal for o in outcomes.values())
        return FleetOutcome(
            robots=outcomes,
            status=st.status or "interrupted",
            min_separation=st.min_separation,
            makespan_s=max(st.finished) if reached and all(t is not None for t in st.finished) else None,
            sim_time_s=float(self.data.time),
            wall_time_s=st.wall_s,
            timing=timing,
            last_frame=outcomes[self.names[0]].last_frame,
        )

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

    def _finish(self, i: int) -> None:
        """Robot i is done (its verdict is in its lane): it stops where it is, its wheels held at rest."""
        self.state.finished[i] = float(self.data.time)
        self.lanes[i].state.setpoints = (0.0, 0.0)
        self.lanes[i].state.hold = "done"

    def _collision(self, robots: list[int]) -> None:
        """A contact ends the fleet's run: the robots in it collided, those still running are halted."""
        st = self.state
        for i, lane in enumerate(self.lanes):
            if i in robots:
                lane._collided()
            elif lane.state.status is None:
                lane.state.status = Status.HALTED
                lane.state.failure = f"the run ended on {', '.join(self.names[j] for j in robots)}'s collision"
            if st.finished[i] is None:
                st.finished[i] = float(self.data.time)
        st.status = Status.COLLISION
        st.min_separation = min(self._separation(st.min_separation), 0.0) if len(self.lanes) > 1 else st.min_separation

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

    def _others(self, i: int, t: float) -> Others:
        """The other robots as robot i knows them at sim time t (sim/loop/replanning.py's Others): from the camera
        (each one's estimate, or its start before it is first seen), by the coordination's rules (module doc)."""
        seen = self._seen(t)
        rows = [j for j in range(len(self.lanes)) if j != i]
        tracks = []
        for j in rows:
            pose, _, still, done = seen[j]
            # Those before it in a prioritized fleet are planned round where their paths take them.
            tracks.append(
                self._track(j, pose) if self.prioritized and j < i and not done and j < self.state.ready else None
            )
        return Others(
            centres=np.array([seen[j][0][:2] for j in rows], dtype=float).reshape(-1, 2),
            velocities=np.array([seen[j][1] for j in rows], dtype=float).reshape(-1, 2),
            radii=np.full(len(rows), self.robot.circumscribed_radius),
            tracks=tuple(tracks),
            planned=np.array([j < i or seen[j][2] or not self.prioritized for j in rows], dtype=bool),
            guarded=np.array([j < i or seen[j][2] for j in rows], dtype=bool),
        )

    def _seen(self, t: float) -> list[tuple]:
        """Every robot as the camera sees it at sim time t: (pose (3,), velocity (2,), whether it stands still,
        whether it is done), made once an instant for all the robots that ask."""
        st = self.state
        if st.seen is not None and st.seen[0] == t:
            return st.seen[1]
        seen = []
        for j, lane in enumerate(self.lanes):
            ready = j < st.ready
            pose = lane.estimator.pose if ready else None
            if pose is None:
                start = self.scenario.robots[j].start
                pose, v = np.array([start.x, start.y, start.theta]), 0.0
            else:
                v = lane.estimator.twist[0]
            done = ready and st.finished[j] is not None
            still = not ready or done or lane.state.hold is not None or abs(v) < STATIONARY_SPEED
            velocity = (0.0, 0.0) if still else (v * math.cos(pose[2]), v * math.sin(pose[2]))
            seen.append((pose, velocity, still, done))
        st.seen = t, seen
        st.tracks = {}
        return seen

    def _track(self, j: int, pose: np.ndarray) -> np.ndarray:
        """Where robot j's path takes it from `pose` over the prediction horizon at its cruise speed (TRACK_POINTS
        points, held at its goal): made once an instant (_seen starts each instant's afresh)."""
        if j in self.state.tracks:
            return self.state.tracks[j]
        lane = self.lanes[j]
        path = lane.scoring_path
        known, hint = self.state.hints.get(j, (None, 0))
        hint, s_now, *_ = path_errors(path, pose, hint if known is path else 0)
        self.state.hints[j] = path, hint
        horizon = PREDICTION_HORIZON_S + lane.scenario.camera.latency_s
        along = np.clip(
            s_now + lane.scenario.controller.cruise_speed * np.linspace(0.0, horizon, TRACK_POINTS), 0.0, path.length
        )
        track = np.column_stack(
            [np.interp(along, path.s, path.points[:, 0]), np.interp(along, path.s, path.points[:, 1])]
        )
        self.state.tracks[j] = track
        return track


def footprint_gap(footprint: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """The distance (m) between two robots' footprints, a convex polygon (k, 2) in the robot's frame, at poses a and
    b (3,): the nearest a corner of one comes to a side of the other; negative, by as much, when they overlap."""
    placed = []
    for pose in (a, b):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        placed.append(footprint @ np.array([[c, s], [-s, c]]) + pose[:2])
    # Each polygon's corners (2, k, 1, 2) against the other's sides (2, 1, k, 2), both ways in one go.
    corners = np.stack(placed)[:, :, None, :]
    starts = np.stack(placed[::-1])[:, None, :, :]
    ends = np.roll(starts, -1, axis=2)
    distance = segment_point_distance(starts, ends, corners).min(axis=2)
    step = ends - starts
    cross = step[..., 0] * (corners[..., 1] - starts[..., 1]) - step[..., 1] * (corners[..., 0] - starts[..., 0])
    inside = (cross >= 0).all(axis=2)  # counter-clockwise: inside is on the left of every side
    return float(np.where(inside, -distance, distance).min())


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
    ready: int = 0  # robots reset for this run, in order (those after plan from the ones before)
    status: str | None = None
    min_separation: float = math.inf
    wall_s: float = 0.0
    timing: Timing = field(default_factory=Timing)
    hints: dict = field(default_factory=dict)  # each robot's (path in force, nearest point on it), as others track it
    seen: tuple | None = None  # (sim time, every robot as the camera sees it then)
    tracks: dict = field(default_factory=dict)  # the tracks made at that time, by robot
