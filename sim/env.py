"""The process environment the testbed runs in: its defaults, set once when `sim` is imported, and what each
process it starts (a sweep's run, a Ray task, the camera's capture process) is given.

- MUJOCO_GL=egl: MuJoCo picks its OpenGL backend when it is first imported, so the headless default (EGL, no
  display) is set before any module of the package imports mujoco.
- LP_NUM_THREADS=0: llvmpipe rasterizes in the calling thread. Handing each render to rasterizer threads and
  waiting for them cost more than it saved at this camera's sizes (a 96 x 96 window 0.34 ms against 0.14 ms
  in-thread, a 640 x 480 frame 1.9 ms either way; `paper_ideal` 1.2 s against 1.3 s), and N jobs at once then
  take one core each.
- OPENCV_FOR_THREADS_NUM=1: OpenCV on the calling thread too; the decoder's images are a 96 x 96 window and
  profiles of a few hundred samples, and waking OpenCV's pool for each cost more than it saved (a `paper_ideal`
  run's decoding 0.33 s pooled against 0.27 s in-thread).
- DIFFBOT_CAPTURE=inline (for child runs): a process per core already, so a run captures its frames on its own
  thread rather than in a process beside it (sim/loop/transport.py).

A user's own value of any of these wins.
"""

import os

DEFAULTS = {"MUJOCO_GL": "egl", "LP_NUM_THREADS": "0", "OPENCV_FOR_THREADS_NUM": "1"}
CAPTURE = "DIFFBOT_CAPTURE"  # "inline": every frame on the loop's thread; unset: a process of its own with latency
INLINE = "inline"


def set_defaults() -> None:
    """DEFAULTS into this process's environment, where the user has not set them."""
    for key, value in DEFAULTS.items():
        os.environ.setdefault(key, value)


def run_env() -> dict[str, str]:
    """What a child run needs of the environment: DEFAULTS as this process has them, and its capture inline."""
    return {**{key: os.environ.get(key, value) for key, value in DEFAULTS.items()}, CAPTURE: INLINE}


def child_env(**extra: str) -> dict[str, str]:
    """This process's whole environment with run_env() over it, and `extra`: for a child process of the testbed's."""
    return {**os.environ, **run_env(), **extra}


def captures_inline() -> bool:
    """Whether this process was asked to capture every frame inline."""
    return os.environ.get(CAPTURE) == INLINE
