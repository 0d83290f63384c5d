"""The outputs wing: a run's output folder (locked, its files appearing together or not at all), its Rerun
recording, and the plan's figure; sim/outputs/log.py: the one Log interface the recording, the bag and the
tee implement.
"""

from sim.outputs.figure import draw_plan_figure
from sim.outputs.folder import OutputBusy, OutputDir, OutputError, OutputUnusable
from sim.outputs.log import Event, Log, NullLog, TeeLog
from sim.outputs.recording import RunLog, close_recording, open_recording

__all__ = [
    "Event",
    "Log",
    "NullLog",
    "TeeLog",
    "OutputBusy",
    "OutputDir",
    "OutputError",
    "OutputUnusable",
    "RunLog",
    "close_recording",
    "draw_plan_figure",
    "open_recording",
]
