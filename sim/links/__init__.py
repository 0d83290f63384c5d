"""The links wing: a run's ties to other processes, over UDP on OSC: the TUIO 1.1 stream of the decoded tag, as
reacTIVision sends it, and an external controller driving the wheels.
"""

from sim.links.external import ControllerSilent, ExternalController
from sim.links.tuio import AddressError, TuioConfig, TuioStream, parse_address

__all__ = ["AddressError", "ControllerSilent", "ExternalController", "TuioConfig", "TuioStream", "parse_address"]
