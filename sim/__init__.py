"""diffbot's simulation side: MuJoCo world, camera, tag decoding, control, logging; and its Python API.

    import sim
    scenario = sim.load_scenario("paper")          # a name or a path
    result = sim.run(scenario, seed=0, out=None)   # result.summary is summary.json's dict

MuJoCo picks its OpenGL backend when it is first imported, so the headless default (EGL, no
display) is set here, before any module of this package imports mujoco. A user's own MUJOCO_GL wins.
So is the software renderer's threading: llvmpipe rasterizes in the calling thread (LP_NUM_THREADS=0). Handing
each render to rasterizer threads and waiting for them cost more than it saved at this camera's sizes: a
96 x 96 window 0.34 ms against 0.14 ms in-thread, a 640 x 480 frame 1.9 ms either way, and every loop profile
ran faster in-thread (`paper_ideal` 1.2 s against 1.3 s); N jobs at once then take one core each. A user's
own LP_NUM_THREADS wins too. OpenCV likewise runs on the calling thread (OPENCV_FOR_THREADS_NUM=1): the decoder's
images are a window of 96 x 96 and profiles of a few hundred samples, and waking OpenCV's pool for each cost more
than it saved (a `paper_ideal` run's decoding 0.33 s pooled against 0.27 s in-thread).
The API's names load on first use, so importing the package imports nothing else.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")

__all__ = ["load_scenario", "run", "RunResult", "Simulation", "ScenarioError"]
_API = {
    "load_scenario": "sim.scenario.parse",
    "ScenarioError": "sim.scenario.parse",
    "run": "sim.loop.experiment",
    "RunResult": "sim.loop.experiment",
    "Simulation": "sim.loop.simulation",
}


def __getattr__(name: str):
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
