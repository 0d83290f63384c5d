"""One robot's guard in a world that moves: when it plans again, when its safety layer stops it for an obstacle
predicted in its way, how a held robot brakes, and when it is let go (sim/loop/replanning.py's machinery put to one
lane's use). A robot alone and a fleet's robot differ in one thing here: how a command that jumps is followed."""

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from planner.geometry import wrap_angle
from planner.problem import NoPathError
from planner.pso_planner import Plan
from sim.control.path import PathGeometry, path_errors
from sim.control.plugins import PluginFailed
from sim.control.samson import BRAKE_FACTOR, FOLLOW_TURN_DEG
from sim.loop.outcome import Hold, Status
from sim.loop.planning import InvalidPathError, inflation, problem_from, replan
from sim.loop.replanning import (
    CHECK_PERIOD_S,
    MIN_REPLAN_INTERVAL_S,
    NO_REPLAN_M,
    SAFETY_DECELERATION,
    SAFETY_PERIOD_S,
    look_s,
)
from sim.outputs.log import Event
from sim.scenario.model import ScenarioError
from sim.scenario.validate import check_clearance
from sim.world.config import Pose
from sim.world.kinematics import body_velocity, wheel_speeds

# Stopped means slower than this at the axle centre (m/s) and in yaw (rad/s).
STOPPED_SPEED, STOPPED_YAW = 0.002, 0.01
# A fleet's robot follows a command that jumps (a replan that turns it on the spot, a hold's end) at this many times
# the controller's acceleration and turn acceleration, and no faster; held, it brakes at SAFETY_DECELERATION.
# Measured on `crossing` and `four_cross` under every imperfection: at 2x (1.2 m/s^2 by default) the robot pitches
# under 1 deg; at 2.5x 6.6 deg, at 3x 13.5 deg (the caster lifts); at once 27 deg, the deck striking the floor and the
# tilted plate read 4 cm off, so the filter rejects the camera for seconds. A robot alone is not slewed (this cost
# `crossing` 3.5 -> 13 mm of cross-track and `patrol` seed 4 a contact): held, it brakes at BRAKE_FACTOR times the
# controller's acceleration, and a replan that would turn it round plans from where it comes to rest braking along
# its path (Guard.braking_rest).
SLEW_FACTOR = 2.0
# Why the loop holds a robot, as a run that ends held says it.
HOLD_REASONS = {
    Hold.SAFETY: "the safety layer stopped it for an obstacle predicted in its way, and no replan found a way round",
    Hold.NO_PATH: "no path to the goal in the world as known (planning again every replan period)",
}
# A robot braking to a stop before it turns onto its new path is not replanned until it should have stopped and this
# much more (s): the controller's stop on the path in force and the plan from its end belong together.
BRAKING_GRACE_S = 0.1


@dataclass
class GuardState:
    """What the guard keeps over one run."""

    hold: Hold | None = None  # why the robot is held at rest (HOLD_REASONS), or Hold.DONE in a fleet
    held_since: float = 0.0  # when the hold in force began (s sim)
    next_look: float = 0.0  # when the safety layer looks next
    replan_now: bool = False  # the safety layer asks for a way out
    replanned_since_stop: bool = False  # a safety stop ends only with a replan whose path is clear
    replans: int = 0
    replan_times: list = field(default_factory=list)
    safety_stops: int = 0
    last_replan: float = -math.inf
    next_replan: float = math.inf
    next_check: float = 0.0
    path_index: int = 0  # the estimate's nearest point on the path in force
    planned_with: np.ndarray | None = None  # the known obstacle velocities the path in force was planned with
    braking_until: float = -math.inf  # a robot braking onto a sharp corner of its path is not replanned before this


class Guard:
    """A lane's replanning and safety layer (its world's `moving` machinery); with nothing moving, only its holds
    and its brakes are used."""

    def __init__(self, lane) -> None:
        """lane: the sim/loop/lane.py Lane this belongs to (it imports this module, so the type is not named)."""
        self.lane = lane
        self.state = GuardState()

    def reset(self, start_problem) -> None:
        """A run's start: nothing held; in a world that moves, the first replan due a replan period in."""
        lane = self.lane
        self.state = st = GuardState()
        if lane.moving is not None:
            st.planned_with = lane.moving.planned_velocities(0.0)
            st.next_replan = lane.scenario.planner.replan_period_s
            if len(lane.path) == 1 and not np.allclose(start_problem.start_xy, start_problem.goal_xy):
                self.stop(0.0, Hold.NO_PATH, "no path at the start: holding, planning again")

    @property
    def hold(self) -> Hold | None:
        return self.state.hold

    def look(self, estimate: np.ndarray, t: float) -> None:
        """In a world that moves, before the controller's step: replan when the mode says to (from the estimate),
        and stop the robot when an obstacle is predicted within its reach before it could brake."""
        lane, st = self.lane, self.state
        w, mode = lane.moving, lane.replan_mode
        due = mode != "never" and ((st.hold is not None and t >= st.next_replan) or st.replan_now)
        if mode == "periodic":
            due = due or t >= st.next_replan
        elif mode == "on_change" and t >= st.next_check:
            st.next_check = t + CHECK_PERIOD_S
            st.path_index = path_errors(lane.scoring_path, estimate, st.path_index)[0]
            due = (
                due
                or w.velocities_changed(t, st.planned_with)
                or w.path_blocked(t, estimate[:2], lane.path, st.path_index)
            )
        goal = lane.scenario.goal
        near_goal = math.hypot(estimate[0] - goal.x, estimate[1] - goal.y) < NO_REPLAN_M
        due = due and t >= st.braking_until  # braking to the stop its path in force was planned from: committed
        if due and t - st.last_replan >= MIN_REPLAN_INTERVAL_S - 1e-9 and (st.hold is not None or not near_goal):
            self.replan(estimate, t)
            if not lane.running:
                return
        if t < st.next_look and st.hold != "safety":
            return
        # The safety layer looks every SAFETY_PERIOD_S (at least every control period): the time to its next look
        # is part of the reaction it allows.
        period = max(SAFETY_PERIOD_S, 1.0 / lane.scenario.controller.rate_hz)
        st.next_look = t + period - 1e-9
        speed = lane.commanded_speed()
        st.path_index, s_now, *_ = path_errors(lane.scoring_path, estimate, st.path_index)
        cruise, latency = lane.scenario.controller.cruise_speed, lane.scenario.camera.latency_s
        if st.hold == "safety":
            # Only a replan hands the robot back: its new path, driven at cruise, must keep clear of every mover, or
            # at least be clearer than staying where it is (an obstacle coming at the robot at rest). A robot alone
            # is handed back once it has braked to rest: the controller would take it on at the hold's speed.
            if st.replanned_since_stop and (not lane.alone or speed <= STOPPED_SPEED):
                look = look_s(cruise, period, latency)
                go = w.danger(t, lane.scoring_path, 0.0, cruise, period)
                stay = w.danger(t, lane.scoring_path, 0.0, 0.0, period, look)
                if go is None or go[0] >= w.release_gap:
                    self.release(t, "a replan's path is clear")
                elif stay is not None and stay[0] < w.stop_gap and go[0] > stay[0]:
                    self.release(t, "staying is worse than the replan's path")
                else:
                    st.replanned_since_stop = False
        elif st.hold is None and speed > 0.0:
            go = w.danger(t, lane.scoring_path, s_now, speed, period)
            if go is not None and go[0] < w.stop_gap:
                # A stop helps only if standing here keeps further from the obstacle than going on: else the robot
                # goes on, and the planner is asked at once for a way out.
                stay = w.danger(t, lane.scoring_path, s_now, 0.0, period, look_s(speed, period, latency))
                gap, obstacle = go
                if stay is None or stay[0] > gap:
                    self.stop(
                        t, Hold.SAFETY, f"safety stop: obstacles[{obstacle}] predicted {gap:.3f} m from the robot"
                    )
                else:
                    st.replan_now = True

    def stop(self, t: float, why: Hold, text: str) -> None:
        """Hold the robot from sim time t, for `why`; the replan that may free it is due at once."""
        st = self.state
        if st.hold is None:
            st.safety_stops += 1
            st.held_since = t
            self.lane.log.event(Event.SAFETY, self.lane.state.step, t, text, warn=True)
        st.hold = why
        st.replanned_since_stop = False
        st.next_replan = min(st.next_replan, t)  # and plan round it at once (when the mode replans at all)

    def release(self, t: float, why: str) -> None:
        self.state.hold = None
        self.lane.log.event(Event.SAFETY, self.lane.state.step, t, f"moving again: {why}")

    def park(self) -> None:
        """A fleet's robot that is done: held at rest for the rest of the run."""
        self.state.hold = Hold.DONE

    def replan(self, estimate: np.ndarray, t: float) -> None:
        """Plan again from the estimate, in the world as known now; hand the new path to the controller. No path now
        holds the robot, and it tries again a replan period later; a planner's failure ends the run."""
        lane, st, s = self.lane, self.state, self.lane.scenario
        st.last_replan, st.replan_now = t, False
        st.next_replan = t + (s.planner.replan_period_s if lane.replan_mode == "periodic" else MIN_REPLAN_INTERVAL_S)
        started = time.perf_counter()
        try:
            plan = self.plan_from(lane.moving.problem(t, estimate))
            # A robot alone at speed that the new path would turn round brakes along the path in force first, and
            # is planned for from where it comes to rest: stopping at once from cruise pitched it 27 deg.
            rest = self.braking_rest(estimate, plan.path)
            if rest is not None:
                plan = self.plan_from(lane.moving.problem(t, rest))
                st.braking_until = t + lane.commanded_speed() / self.braking() + BRAKING_GRACE_S
        except NoPathError:
            st.replans += 1
            st.replan_times.append(time.perf_counter() - started)
            if st.hold != "safety":  # a safety stop stays one: only a clear path ends it
                self.stop(t, Hold.NO_PATH, "no path now: holding, planning again")
            st.next_replan = t + MIN_REPLAN_INTERVAL_S
            lane.log.event(Event.REPLAN, lane.state.step, t, "replan: no path now", warn=True)
            return
        except (InvalidPathError, PluginFailed) as error:
            lane.end(Status.PLANNER_FAILED, str(error))
            return
        elapsed = time.perf_counter() - started
        st.replans += 1
        st.replan_times.append(elapsed)
        st.path_index = 0
        lane.follow(plan.path)
        st.planned_with = lane.moving.planned_velocities(t)
        if st.hold == "no path":
            self.release(t, "a path opened")
            lane.allow(t, plan.length)  # a robot held for want of a path has the time its new path needs from now on
        elif st.hold == "safety":
            st.next_replan = t + MIN_REPLAN_INTERVAL_S  # held, it looks for a way out at the fastest rate
        st.replanned_since_stop = True
        lane.log.plan_version(lane.state.step, t, plan.path)
        lane.log.event(
            Event.REPLAN, lane.state.step, t, f"replan {st.replans}: {1e3 * elapsed:.1f} ms, {plan.length:.3f} m"
        )

    def retarget(self, goal: Pose, estimate: np.ndarray, t: float) -> None:
        """The goal replaced at sim time t: a goal outside the arena or within an obstacle's clearance is refused
        (counted, and said in the run's events); else the plan to it from the estimate is the path in force."""
        lane = self.lane
        s = dataclasses.replace(lane.scenario, goal=goal)
        try:
            check_clearance(s, inflation(lane.robot, s.planner), lane.robot.circumscribed_radius, check_start=False)
        except ScenarioError as error:
            lane.goals_refused += 1
            lane.log.event(Event.REPLAN, lane.state.step, t, f"new goal refused: {error}", warn=True)
            return
        lane.scenario, lane.goals = s, lane.goals + 1
        if lane.moving is not None:
            lane.moving.scenario = s
        problem = problem_from(s, lane.robot, estimate) if lane.moving is None else lane.moving.problem(t, estimate)
        started = time.perf_counter()
        try:
            plan = self.plan_from(problem)
        except NoPathError:
            self.state.replans += 1
            self.state.replan_times.append(time.perf_counter() - started)
            self.stop(t, Hold.NO_PATH, "no path to the new goal: holding")
            return
        except (InvalidPathError, PluginFailed) as error:
            lane.end(Status.PLANNER_FAILED, str(error))
            return
        self.state.replans += 1
        self.state.replan_times.append(time.perf_counter() - started)
        self.state.path_index = 0
        lane.follow(plan.path, new_goal=True)
        lane.allow(t, plan.length)
        lane.log.plan_version(lane.state.step, t, plan.path)
        lane.log.event(Event.REPLAN, lane.state.step, t, f"new goal ({goal.x:.3f}, {goal.y:.3f}): {plan.length:.3f} m")

    def plan_from(self, problem) -> Plan:
        """A replan of this problem, at the scenario's budget and spacing."""
        lane, p = self.lane, self.lane.scenario.planner
        return replan(lane.planner, problem, lane.replan_rng, p.replan_budget_s, p.spacing_m, lane.planner_name)

    def braking(self) -> float:
        """The deceleration (m/s^2) the robot stops at before a turn: BRAKE_FACTOR times the controller's."""
        return BRAKE_FACTOR * self.lane.scenario.controller.acceleration

    def braking_rest(self, estimate: np.ndarray, path: np.ndarray) -> np.ndarray | None:
        """Where a robot alone at speed comes to rest braking along the path in force, as a pose (3,), when `path`
        (a replan's, from the estimate) leaves that path's course by more than FOLLOW_TURN_DEG; else None."""
        lane = self.lane
        speed, course = lane.commanded_speed(), lane.scoring_path
        if not lane.alone or speed <= STOPPED_SPEED or course.length == 0.0 or len(path) < 2:
            return None
        _, s, *_ = path_errors(course, estimate, self.state.path_index)
        _, heading = point_on(course, s)
        if abs(wrap_angle(math.atan2(*(path[1] - path[0])[::-1]) - heading)) <= math.radians(FOLLOW_TURN_DEG):
            return None
        rest, heading = point_on(course, min(s + speed * speed / (2.0 * self.braking()), course.length))
        return np.array([*rest, heading])

    def braked(self, setpoints: tuple[float, float]) -> tuple[float, float]:
        """A held robot's wheel setpoints one control period nearer rest: its speed down by SAFETY_DECELERATION's
        share (what the safety layer counts on), its turn by the controller's turn acceleration's. A stop at once
        from cruise pitches the robot 27 degrees onto its nose, the caster lifting and the deck striking the floor,
        and the tag's plate, tilted, reads 4 cm off: the filter then rejects the camera for seconds. A robot alone
        brakes at BRAKE_FACTOR times the controller's acceleration instead (1.2 m/s^2 by default, pitch under 1 deg):
        at the safety layer's 0.6 it went twice as far toward what it stopped for, and `patrol` under every
        imperfection ran into a mover it had stopped for in time."""
        c = self.lane.scenario.controller
        braking = BRAKE_FACTOR * c.acceleration if self.lane.alone else SAFETY_DECELERATION
        return self.slewed(setpoints, (0.0, 0.0), braking, c.turn_acceleration)

    def slewed(
        self,
        previous: tuple[float, float],
        wanted: tuple[float, float],
        acceleration: float | None = None,
        turn_acceleration: float | None = None,
    ) -> tuple[float, float]:
        """The wheel setpoints `wanted`, their speed and turn changed from `previous` by at most `acceleration`
        (m/s^2) and `turn_acceleration` (rad/s^2) a control period; by default SLEW_FACTOR times the controller's (a
        command that binds them is one that jumps: after a hold, or a replan)."""
        lane = self.lane
        c, r, half = lane.scenario.controller, lane.robot.wheel_radius, lane.robot.half_track
        period = 1.0 / c.rate_hz
        dv = period * (SLEW_FACTOR * c.acceleration if acceleration is None else acceleration)
        dw = period * (SLEW_FACTOR * c.turn_acceleration if turn_acceleration is None else turn_acceleration)
        v0, w0 = body_velocity(*previous, r, half)
        v1, w1 = body_velocity(*wanted, r, half)
        if abs(v1 - v0) <= dv and abs(w1 - w0) <= dw:
            return wanted
        v, omega = min(max(v1, v0 - dv), v0 + dv), min(max(w1, w0 - dw), w0 + dw)
        return lane.limit_wheels(*wheel_speeds(v, omega, r, half))


def point_on(path: PathGeometry, s: float) -> tuple[np.ndarray, float]:
    """The path's point (2,) at arc length s (m, within its length) and its heading there (rad)."""
    k = min(int(np.searchsorted(path.s, s, side="right")) - 1, len(path.s) - 2)
    span = path.s[k + 1] - path.s[k]
    share = (s - path.s[k]) / span if span > 0 else 0.0
    return path.points[k] + share * (path.points[k + 1] - path.points[k]), float(path.heading[k])
