"""The one stepper: the world's physics, its moving obstacles and the lanes (one robot's loop each) stepped together,
one control period a call, paced by the wall clock where asked. Simulation is a stepper with one lane; Fleet, one
with a lane per robot and the coordination between them.

In each physics step of a period, every lane in order: its frames and poses due, and at the period's start its
controller; the movers where they are; every lane's wheel PIs; one mj_step; every lane's contact and motors. A lane
whose run ends stops where it is (its wheels held at rest) while the others go on; once none goes on, the period
ends there.
"""

import time
from collections.abc import Sequence

import mujoco
import numpy as np

from sim.loop.lane import Lane
from sim.loop.outcome import Timing
from sim.world.motion import Movers


def control_steps(rate_hz: float, timestep: float) -> int:
    """Physics steps per control period; the scenario's validation has made it a whole number."""
    return max(1, round(1.0 / (rate_hz * timestep)))


class Stepper:
    """Physics and lanes stepped together; subclasses say what a lane's end and a contact mean for the run."""

    model: mujoco.MjModel
    data: mujoco.MjData
    lanes: Sequence[Lane]
    movers: Movers | None  # the world's moving obstacles (None: nothing moves)
    realtime: bool

    def start_stepper(self, rate_hz: float) -> None:
        """Once the world and the lanes are built: the period's physics steps, and nothing stepped yet."""
        self.control_every = control_steps(rate_hz, self.model.opt.timestep)
        self.paired = len(self.lanes) > 1  # whether contacts() has robots to find touching
        self.timestep = self.model.opt.timestep
        self.stepped = False
        self.timing = Timing()  # the stepper's own: physics_s
        self.wall_s = 0.0
        self._mover_end: tuple[float, np.ndarray] | None = None

    def reset_world(self) -> None:
        """The world back at its start: MuJoCo's state reset, the movers where they are at time 0."""
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        if self.movers is not None and self.movers.any:
            self.data.mocap_pos[:] = self.movers.mocap(0.0)
            mujoco.mj_forward(self.model, self.data)
        self.stepped = True
        self.timing = Timing()
        self.wall_s = 0.0
        self._mover_end = None

    @property
    def done(self) -> bool:
        """Whether the run has ended."""
        raise NotImplementedError

    def step(self) -> None:
        """One control period: each lane's controller on its estimate, then the physics (and frames) until the next."""
        if not self.stepped or any(lane.state is None for lane in self.lanes):
            name = type(self).__name__
            raise RuntimeError(
                f"{name}.step() before reset(seed): reset plans the run and puts each robot on its start"
            )
        if self.done:
            return
        started = time.perf_counter()
        d, lanes = self.data, self.lanes
        movers = self._mover_steps() if self.movers is not None and self.movers.any else None
        for k in range(self.control_every):
            for i, lane in enumerate(lanes):
                running = lane.running
                if not lane.before_step(k) and running:
                    self.lane_ended(i)
            if k == 0 and not any(lane.running for lane in lanes):  # a run ends at a control step, or on a contact
                break
            if movers is not None:
                d.mocap_pos[:] = movers[k]
            for lane in lanes:
                lane.drive_wheels()
            t0 = time.perf_counter()
            mujoco.mj_step(self.model, d)
            self.timing.physics_s += time.perf_counter() - t0
            touched = [i for i, lane in enumerate(lanes) if lane.after_step()]
            if self.paired:
                touched += self.contacts()
            if touched:
                self.collision(sorted(set(touched)))
                break
            self.physics_stepped(k)
        for i, lane in enumerate(lanes):
            running = lane.running
            lane.end_period()
            if running and not lane.running:
                self.lane_ended(i)
        self.period_ended()
        if self.realtime:  # sim time never runs ahead of the wall clock's since the run began
            ahead = d.time - (self.wall_s + time.perf_counter() - started)
            if ahead > 0:
                time.sleep(ahead)
        self.wall_s += time.perf_counter() - started

    # What a stepper's kind says of its lanes.

    def lane_ended(self, i: int) -> None:
        """Lane i's run has just ended (its status is set): by default it stops where it is."""
        self.lanes[i].park()

    def contacts(self) -> list[int]:
        """The lanes in a contact the lanes do not see themselves (a fleet's robots touching each other)."""
        return []

    def collision(self, touched: list[int]) -> None:
        """A contact ends the run: the lanes touched collided."""
        for i in touched:
            self.lanes[i].collided()

    def physics_stepped(self, k: int) -> None:
        """After the k-th physics step of a period, the run not ended by a contact."""

    def period_ended(self) -> None:
        """After every lane's period has ended."""

    def _mover_steps(self) -> np.ndarray:
        """Where each mocap body is at each physics step (control_every, k, 3) of the period starting now: exact at
        its ends, linear between; exact at every step for a mover that appears in it."""
        movers, n, t0 = self.movers, self.control_every, self.data.time
        # The last period's far end is this one's near end.
        end = self._mover_end
        a = end[1] if end is not None and end[0] == t0 else movers.mocap(t0)
        b = movers.mocap(t0 + n * self.timestep)
        self._mover_end = t0 + n * self.timestep, b
        table = a[None] + (b - a)[None] * (np.arange(n) / n)[:, None, None]
        appearing = a[:, 2] != b[:, 2]
        if appearing.any():
            for j in range(n):
                table[j, appearing] = movers.mocap(t0 + j * self.timestep)[appearing]
        return table


def merged(timings: Sequence[Timing]) -> Timing:
    """The wall time of several parts of the loop, stage by stage."""
    total = Timing()
    for timing in timings:
        for key, value in vars(timing).items():
            setattr(total, key, getattr(total, key) + value)
    return total
