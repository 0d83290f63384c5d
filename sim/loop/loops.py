"""The loop a scenario runs in, whatever it holds: a Simulation for one robot, a Fleet for [[robots]]. Both answer
the run's questions alike (reset, step, done, result, plans in scenario.members' order, run_result, pinhole,
decoder_camera, robot, close), so sim.run asks them without asking which it has."""

from collections.abc import Sequence

from sim.control.plugins import Controller, FrameSink, Planner
from sim.loop.fleet import Fleet
from sim.loop.simulation import Simulation
from sim.outputs.log import Log
from sim.scenario.model import Scenario


def open_loop(
    scenario: Scenario,
    *,
    logs: Sequence[Log] | None = None,
    planner: Planner | None = None,
    controller: Controller | None = None,
    frame_sinks: Sequence[FrameSink] = (),
    realtime: bool = False,
) -> Simulation | Fleet:
    """The scenario's loop; logs: one a robot, in scenario.members' order (None: nothing recorded); planner and
    controller replace a robot alone's (a fleet's robots name theirs, and sim.run refuses them before)."""
    if scenario.is_fleet:
        return Fleet(scenario, logs=logs, frame_sinks=frame_sinks, realtime=realtime)
    return Simulation(
        scenario,
        planner=planner,
        controller=controller,
        log=logs[0] if logs else None,
        frame_sinks=frame_sinks,
        realtime=realtime,
    )
