"""The outputs wing: a run's output folder (locked, its files appearing together or not at all), its Rerun
recording, its ROS 2 bag and its live ROS 2 node, and the plan's figure; sim/outputs/log.py: the one Log interface
the recording, the bag, the live node and the tee implement.

Its face names the modules the other wings use (they import from those modules themselves); importing one
loads nothing else of the wing.
"""

__all__ = ["figure", "folder", "log", "recording", "ros2", "rosbag"]
