"""`diffbot bench --only camera`: the decoder under each imperfection of a real camera, beside AprilTag 3.

Random robot poses over the `open` arena; each condition alone on the ideal 640 x 480 camera, then the paper's chain
(all of its at once), and all of them again at 1280 x 960. Every frame goes
through the scenario's own chain (renders over the exposure, lens, noise, stream) and is decoded three ways:
around a prediction 1 cm off (the loop after a miss), with no prediction (the full-frame search), and tracked
from a pose 2 mm / 0.5 deg off after a decode (the loop's usual path); and a fourth, from the window the
area-of-interest readout renders around that prediction, with the same noise. AprilTag 3 (pupil-apriltags, a bench
extra) reads the same frames, whole, upsampled 2x with decimation 1; its corners go through the same pose fit
and the same camera model as ours, so the rows compare the corners alone (position and heading). Times, every
decoder on one thread: a decode round the prediction, the full-frame search (no prediction), a tracked frame (and
the same frame tracked by the edges alone, `detector.pattern_fit = false`: the tracked path before the pattern
fit), and AprilTag 3 on the frame 2x and as it comes (decimation 1).
"""

import dataclasses
import math
import statistics
import time

import cv2
import mujoco
import numpy as np

from planner.geometry import wrap_angle
from sim.camera.config import CameraConfig
from sim.camera.detector import TagDetector
from sim.camera.noise import SensorNoise
from sim.camera.optics import Optics
from sim.camera.render import OverheadCamera
from sim.camera.windows import WindowCamera, window_side
from sim.experiments.tables import Table
from sim.loop.decoder import decoder_camera
from sim.scenario.parse import load_scenario
from sim.world.build import build_model
from sim.world.robot import resolve_ids, robot_params

# (label, [camera] settings, speed (m/s) and yaw rate (rad/s) of the robot during the exposure).
BLUR_MOTION = (0.35, 1.0)
CONDITIONS = (
    ("ideal", {}, None),
    ("motion blur 30 ms, 0.35 m/s + 1 rad/s", {"exposure_s": 0.03}, BLUR_MOTION),
    ("defocus 1 px", {"defocus_px": 1.0}, None),
    ("vignetting 40 %", {"vignetting": 0.4}, None),
    ("read noise 20", {"noise_std": 20.0}, None),
    ("JPEG stream, quality 75", {"stream_jpeg_quality": 75}, None),
    ("distortion k1 -0.2, board calibration", {"distortion": (-0.2, 0.0, 0.0, 0.0, 0.0), "calibration": "board"}, None),
    ("distortion k1 -0.2, truth", {"distortion": (-0.2, 0.0, 0.0, 0.0, 0.0)}, None),
    ("distortion k1 -0.2, decoder not told", {"distortion": (-0.2, 0.0, 0.0, 0.0, 0.0)}, "untold"),
)
# The same decoder on a camera of twice the resolution (the tag's cells 5.4 px wide): each imperfection alone again.
LARGE = {"width": 1280, "height": 960}
LARGE_CONDITIONS = tuple(
    (f"1280 x 960: {label}", {**settings, **LARGE}, motion) for label, settings, motion in CONDITIONS
)
RENDERS_PER_EXPOSURE = 6
PREDICTION_OFF_M, TRACK_OFF_M, TRACK_OFF_RAD = 0.01, 0.002, math.radians(0.5)
# pupil-apriltags lists the corners the other way round from OpenCV's ArUco (found on a rendered frame: its
# corners 1, 0, 3, 2 are ArUco's 0, 1, 2, 3), and puts pixel centres at +0.5 where OpenCV puts them at 0.
APRILTAG3_ORDER = (1, 0, 3, 2)


def bench_camera(quick: bool) -> list[Table]:
    count = 40 if quick else 150
    theirs = _apriltag3()
    # The paper's own chain (models/scenarios/paper.toml's [camera]: every imperfection at once, the board's
    # calibration), the robot moving as in the motion-blur row.
    paper_camera = dataclasses.asdict(load_scenario("paper").camera)
    paper = ("the paper's chain (`paper`'s camera)", paper_camera, BLUR_MOTION)
    paper_large = ("1280 x 960: the paper's chain", {**paper_camera, **LARGE}, BLUR_MOTION)
    conditions = (*CONDITIONS, paper, *LARGE_CONDITIONS, paper_large)
    # Every decoder on one thread, as AprilTag 3 is (OpenCV would otherwise spread our filters over the cores).
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        rows = [_condition(label, settings, motion, count, theirs) for label, settings, motion in conditions]
    finally:
        cv2.setNumThreads(threads)
        _release(theirs)
    header = [
        "condition",
        "poses",
        "decoded % (predicted)",
        "decoded % (none)",
        "tracked %",
        "decoded % (window)",
        "RMS mm (predicted)",
        "RMS mm (none)",
        "RMS mm (tracked)",
        "RMS mm (window)",
        "max mm",
        "heading RMS deg",
        "AprilTag 3 decoded %",
        "AprilTag 3 RMS mm",
        "AprilTag 3 heading RMS deg",
        "decode ms",
        "AprilTag 3 ms",
        "search ms",
        "AprilTag 3 ms (1x)",
        "tracked ms",
        "tracked ms (edges)",
    ]
    note = "" if theirs else "(pupil-apriltags not installed: pip install -e '.[bench]' for the AprilTag 3 columns)"
    title = (
        "Camera: random poses over the 4 x 3 m arena, 3 m up; 640 x 480 unless the row says otherwise; each "
        "imperfection alone, then the paper's chain (all of its at once), against MuJoCo's truth"
    )
    return [Table(title, header, rows, note)]


def _apriltag3():
    try:
        import pupil_apriltags
    except ImportError:
        return None
    return pupil_apriltags.Detector(families="tag36h11", nthreads=1, quad_decimate=1.0, refine_edges=True)


@dataclasses.dataclass(frozen=True)
class BenchCamera:
    """The `open` arena under a [camera] setting, as the bench reads it: the scenario, its model and a state of it,
    the robot's ids and parameters, the overhead camera (close it) and the camera model its decoder believes."""

    scenario: object
    model: mujoco.MjModel
    data: mujoco.MjData
    ids: object
    params: object
    camera: OverheadCamera
    believed: object


def bench_camera_on(settings: dict) -> BenchCamera:
    """The bench's camera over `open` with these [camera] settings (CameraConfig's keys)."""
    scenario = dataclasses.replace(load_scenario("open"), camera=CameraConfig(**settings))
    model = build_model(scenario.world)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = OverheadCamera(model, data, scenario.camera)
    believed = decoder_camera(scenario.world, camera.truth).model
    return BenchCamera(scenario, model, data, resolve_ids(model), robot_params(model), camera, believed)


def _condition(label: str, settings: dict, motion, count: int, theirs) -> list:
    bench = bench_camera_on(settings)
    scenario, model, ids, params, camera, believed = (
        bench.scenario,
        bench.model,
        bench.ids,
        bench.params,
        bench.camera,
        bench.believed,
    )
    if motion == "untold":
        believed = dataclasses.replace(believed, distortion=np.zeros(5))
        motion = None
    detector = TagDetector(believed, scenario.robot.tag, params.plate_height, scenario.detector)
    # The tracked path as it was before the pattern fit (detector.pattern_fit = false: the edges), on the same frames.
    edges = TagDetector(
        believed, scenario.robot.tag, params.plate_height, dataclasses.replace(scenario.detector, pattern_fit=False)
    )
    optics = Optics(scenario.camera)
    noise = SensorNoise(
        scenario.camera.noise_std, scenario.camera.height, scenario.camera.width, np.random.default_rng(8)
    )
    rng = np.random.default_rng(7)
    found = {"predicted": [], "none": [], "tracked": [], "window": [], "apriltag3": []}
    times = {"ours": [], "apriltag3": [], "search": [], "apriltag3 1x": [], "tracked": [], "edges": []}
    scratch = mujoco.MjData(model)
    mujoco.mj_forward(model, scratch)
    # The area-of-interest path on the same frames: a window rendered around the prediction, with the same
    # noise draws (a twin generator), decoded without a full-frame search.
    windows = WindowCamera(
        camera, window_side(detector.plate_px, scenario.detector.roi_scale, scenario.detector.edge_reach_px)
    )
    window_noise = SensorNoise(
        scenario.camera.noise_std, scenario.camera.height, scenario.camera.width, np.random.default_rng(8)
    )
    window_frame = np.zeros((scenario.camera.height, scenario.camera.width), dtype=np.uint8)
    for _ in range(count):
        start = rng.uniform([0.3, 0.3, -math.pi], [3.7, 2.7, math.pi])
        poses, truth = _exposure_poses(start, scenario.camera.exposure_s, motion)
        gray = optics.deliver(camera.render_exposure(scratch, ids.qpos_root, poses), noise)
        guess_xy = truth[:2] + rng.normal(0, PREDICTION_OFF_M, 2)
        t0 = time.perf_counter()
        detector.since_decode = 0
        predicted = detector.detect(gray, guess_xy)
        times["ours"].append(time.perf_counter() - t0)
        found["predicted"].append(_error(predicted, truth))
        window = windows.around(believed.project(np.array([[*guess_xy, params.plate_height]]))[0])
        rgb = camera.render_exposure(scratch, ids.qpos_root, poses, windows.view(window))
        window_frame[:] = 0
        window.crop(window_frame)[:] = optics.deliver(rgb, window_noise, (window.x0, window.y0))
        detector.since_decode = 0
        found["window"].append(_error(detector.detect(window_frame, guess_xy, search=False), truth))
        detector.since_decode = 0
        t0 = time.perf_counter()
        searched = detector.detect(gray, None)
        times["search"].append(time.perf_counter() - t0)
        found["none"].append(_error(searched, truth))
        detector.since_decode = 1
        guess = truth + np.array([*rng.normal(0, TRACK_OFF_M, 2), rng.normal(0, TRACK_OFF_RAD)])
        t0 = time.perf_counter()
        tracked = detector.detect(gray, guess)
        if tracked is not None and tracked.tracked:
            times["tracked"].append(time.perf_counter() - t0)
        found["tracked"].append(_error(tracked if tracked is not None and tracked.tracked else None, truth))
        edges.since_decode = 0
        if edges.detect(gray, None) is not None:
            t0 = time.perf_counter()
            tracked = edges.detect(gray, guess)
            if tracked is not None and tracked.tracked:
                times["edges"].append(time.perf_counter() - t0)
        if theirs is not None:
            t0 = time.perf_counter()
            corners = _apriltag3_corners(theirs, gray, scenario.robot.tag_id)
            times["apriltag3"].append(time.perf_counter() - t0)
            found["apriltag3"].append(_error(None if corners is None else detector.fit(corners), truth))
            t0 = time.perf_counter()
            theirs.detect(gray)  # the whole frame as it comes: what its search costs beside ours
            times["apriltag3 1x"].append(time.perf_counter() - t0)
    camera.close()
    share = {k: 100.0 * sum(e is not None for e in v) / count for k, v in found.items()}
    rms = {k: _rms([e[0] for e in v if e is not None]) for k, v in found.items()}
    theirs_heading = [e[1] for e in found["apriltag3"] if e is not None]
    every = [e for k in ("predicted", "none", "tracked", "window") for e in found[k] if e is not None]
    return [
        label,
        count,
        share["predicted"],
        share["none"],
        share["tracked"],
        share["window"],
        rms["predicted"],
        rms["none"],
        rms["tracked"],
        rms["window"],
        1e3 * max((e[0] for e in every), default=math.nan) if every else "-",
        math.degrees(math.sqrt(np.mean([e[1] ** 2 for e in every]))) if every else "-",
        share["apriltag3"] if theirs else "-",
        rms["apriltag3"] if theirs else "-",
        math.degrees(math.sqrt(np.mean(np.square(theirs_heading)))) if theirs_heading else "-",
        1e3 * statistics.median(times["ours"]),
        1e3 * statistics.median(times["apriltag3"]) if theirs else "-",
        1e3 * statistics.median(times["search"]),
        1e3 * statistics.median(times["apriltag3 1x"]) if theirs else "-",
        1e3 * statistics.median(times["tracked"]) if times["tracked"] else "-",
        1e3 * statistics.median(times["edges"]) if times["edges"] else "-",
    ]


def _exposure_poses(start: np.ndarray, exposure: float, motion) -> tuple[np.ndarray, np.ndarray]:
    """Poses (k, 3) of the robot over the exposure, driving at `motion` (v, omega) from `start`, and the pose at
    the exposure's middle (what a blurred frame is scored against)."""
    if exposure == 0 or motion is None:
        return start[None], start
    v, omega = motion
    instants = exposure * np.append((np.arange(RENDERS_PER_EXPOSURE) + 0.5) / RENDERS_PER_EXPOSURE, 0.5)
    theta = start[2] + omega * instants
    x = start[0] + v / omega * (np.sin(theta) - math.sin(start[2]))
    y = start[1] - v / omega * (np.cos(theta) - math.cos(start[2]))
    poses = np.column_stack([x, y, theta])
    return poses[:-1], poses[-1]


def _error(detection, truth: np.ndarray):
    if detection is None:
        return None
    return math.hypot(*(detection.pose[:2] - truth[:2])), float(wrap_angle(detection.pose[2] - truth[2]))


def _rms(errors: list[float]):
    return 1e3 * math.sqrt(np.mean(np.square(errors))) if errors else "-"


def _release(detector) -> None:
    """Free AprilTag 3's detector, then its tag families: pupil-apriltags' own __del__ frees the families first, and
    the detector's destroy then reads them (a use-after-free in libapriltag's quick_decode_uninit, pupil-labs/apriltags
    issue 46, that killed one camera bench of seven here with SIGSEGV once its rows were measured)."""
    if detector is None or detector.tag_detector_ptr is None:
        return
    library = detector.libc
    library.apriltag_detector_destroy.restype = None
    library.apriltag_detector_destroy(detector.tag_detector_ptr)
    for family, pointer in detector.tag_families.items():
        destroy = getattr(library, f"{family}_destroy")
        destroy.restype = None
        destroy(pointer)
    detector.tag_detector_ptr = None  # its __del__ then frees nothing


def _apriltag3_corners(detector, gray: np.ndarray, tag_id: int) -> np.ndarray | None:
    big = cv2.resize(gray, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
    for tag in detector.detect(big):
        if tag.tag_id == tag_id:
            return np.asarray(tag.corners)[list(APRILTAG3_ORDER)] / 2 - 0.5
    return None
