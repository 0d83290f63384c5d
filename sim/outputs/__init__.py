"""The outputs wing: a run's output folder (locked, its files appearing together or not at all), its Rerun
recording, and the plan's figure.
"""

from sim.outputs.figure import draw_plan_figure
from sim.outputs.folder import OutputBusy, OutputDir, OutputError, OutputUnusable
from sim.outputs.recording import NullLog, RunLog, close_recording, open_recording

__all__ = [
    "NullLog",
    "OutputBusy",
    "OutputDir",
    "OutputError",
    "OutputUnusable",
    "RunLog",
    "close_recording",
    "draw_plan_figure",
    "open_recording",
]
