"""The control wing: what runs on the robot's side of the loop. Wheel odometry, the pose estimators and the
camera-only velocity fit, the path's geometry, the shipped controllers (Samson's, pure pursuit), the wheels'
PI loops, and the plug-in protocols by which a user's planner or controller takes their place.

Its face names the modules the other wings use (they import from those modules themselves); importing one
loads nothing else of the wing.
"""

__all__ = ["estimator", "frame_velocity", "odometry", "path", "plugins", "samson", "wheel_pi"]
