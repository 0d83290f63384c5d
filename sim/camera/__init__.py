"""The camera wing: the overhead camera as a sensor, on any compiled model that has it. Its configuration, its
pinhole-and-lens model, offscreen rendering, what a real channel does to a frame (optics, read noise, lost
frames), windows of the image, the AprilTag and its decoder, and calibration (the board procedure, the file).

Its face names the modules the other wings use (they import from those modules themselves); importing one
loads nothing else of the wing.
"""

__all__ = [
    "board",
    "calibration",
    "config",
    "detector",
    "jpeg",
    "lens",
    "noise",
    "optics",
    "pinhole",
    "render",
    "tag",
    "windows",
]
