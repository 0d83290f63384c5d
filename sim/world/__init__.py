"""The world wing: the MJCF robot and the arena composed with MjSpec, the robot's physical parameters and the
paper's models of it (kinematics, motors, reduced dynamics), and the ground truth read off the simulation.

Its face names the modules the other wings use (they import from those modules themselves); importing one
loads nothing else of the wing.
"""

__all__ = ["build", "config", "kinematics", "motion", "motor", "robot", "state"]
