"""diffbot's simulation side: MuJoCo world, camera, tag decoding, control, logging.

MuJoCo picks its OpenGL backend when it is first imported, so the headless default (EGL, no
display) is set here, before any module of this package imports mujoco. A user's own MUJOCO_GL wins.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
