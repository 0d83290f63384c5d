"""The optics check's budget against decoding: each combination of imperfections, the contrast the blurs leave,
the contrast the noise asks for (sim/scenario/validate.py), whether the check refuses it, and the share of random
poses on `open` the decoder finds without a prediction (what the budget's constants were fitted to).

    python scripts/optics_budget.py [--poses 40]       # about 2 s a row
"""

import argparse
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from sim.camera.config import CameraConfig  # noqa: E402
from sim.camera.detector import TagDetector  # noqa: E402
from sim.camera.noise import SensorNoise  # noqa: E402
from sim.camera.optics import Optics  # noqa: E402
from sim.experiments.bench_camera import bench_camera_on  # noqa: E402
from sim.scenario.validate import cell_contrast, needed_contrast  # noqa: E402

CELL_PX = 2.7  # the tag's cells at 640 x 480 over the 4 x 3 m arena
ROWS = [
    *({"defocus_px": d, "noise_std": n} for n in (0.0, 8.0, 16.0, 32.0) for d in (1.0, 1.2, 1.4, 1.55, 1.66)),
    *({"defocus_px": d, "stream_jpeg_quality": q} for q in (10, 20, 40, 75) for d in (1.0, 1.2, 1.4)),
    *({"defocus_px": d, "noise_std": 16.0, "vignetting": v} for v in (0.3, 0.6, 0.9) for d in (1.0, 1.2, 1.4)),
    {"defocus_px": 1.66, "noise_std": 16.0, "stream_jpeg_quality": 20, "vignetting": 0.6},
    {"defocus_px": 1.0, "noise_std": 16.0, "stream_jpeg_quality": 20, "vignetting": 0.6},
    {"noise_std": 64.0, "stream_jpeg_quality": 10},
]


def decoded_share(settings: dict, poses: int) -> float:
    """The share of `poses` random poses on `open` under this [camera] decoded by a full-frame search."""
    bench = bench_camera_on(settings)
    scenario, data, ids, camera = bench.scenario, bench.data, bench.ids, bench.camera
    detector = TagDetector(bench.believed, scenario.robot.tag, bench.params.plate_height, scenario.detector)
    optics = Optics(scenario.camera)
    c = scenario.camera
    noise = SensorNoise(c.noise_std, c.height, c.width, np.random.default_rng(8))
    rng = np.random.default_rng(7)
    found = 0
    try:
        for _ in range(poses):
            pose = rng.uniform([0.3, 0.3, -math.pi], [3.7, 2.7, math.pi])
            gray = optics.deliver(camera.render_exposure(data, ids.qpos_root, pose[None]), noise)
            detector.since_decode = 0
            found += detector.detect(gray, None) is not None
    finally:
        camera.close()
    return found / poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=40)
    poses = parser.parse_args().poses
    cv2.setNumThreads(1)
    print("| camera | contrast left | contrast needed | refused | decoded % |\n| --- | --- | --- | --- | --- |")
    for settings in ROWS:
        c = CameraConfig(**settings)
        left = cell_contrast(CELL_PX, c.defocus_px)
        needed = needed_contrast(c.noise_std, c.stream_jpeg_quality, c.vignetting, c.height, c.width)
        shown = ", ".join(f"{k} {v:g}" for k, v in settings.items())
        share = 100 * decoded_share(settings, poses)
        print(f"| {shown} | {left:.3f} | {needed:.3f} | {'yes' if left < needed else 'no'} | {share:.1f} |", flush=True)


if __name__ == "__main__":
    main()
