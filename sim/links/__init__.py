"""The links wing: a run's ties to other processes, over UDP on OSC: the TUIO 1.1 stream of the decoded tag, as
reacTIVision sends it, and an external controller driving the wheels.

Its face names the modules the other wings use (they import from those modules themselves); importing one
loads nothing else of the wing.
"""

__all__ = ["external", "tuio"]
