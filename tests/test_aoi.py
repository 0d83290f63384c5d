"""Area-of-interest readout: a window render is the full render's window, follows the robot, and falls back."""

import math

import cv2
import mujoco
import numpy as np
import pytest
from conftest import SHORT, scenario_dict, short_scenario
from test_camera import Rig, poses

from sim.camera.windows import ALIGN, Backdrop, WindowCamera, window_side
from sim.loop.capture import FrameJob
from sim.loop.simulation import Simulation
from sim.scenario.parse import parse_scenario


def _windows(rig: Rig) -> WindowCamera:
    side = window_side(rig.detector.plate_px, rig.scenario.detector.roi_scale, rig.scenario.detector.edge_reach_px)
    return WindowCamera(rig.camera, side)


def _centre_px(rig: Rig, x: float, y: float) -> np.ndarray:
    return rig.pinhole.project(np.array([[x, y, rig.params.plate_height]]))[0]


@pytest.mark.parametrize("camera", [{}, {"distortion": [-0.2, 0.0, 0.0, 0.0, 0.0]}], ids=["pinhole", "barrel lens"])
def test_a_window_render_is_the_same_window_of_the_full_render(camera):
    """Grey levels within 2 on at least 99 % of the window's pixels, at the arena's middle, edges and corners."""
    rig = Rig(camera=camera)
    windows = _windows(rig)
    for x, y in ((2.0, 1.5), (0.25, 1.5), (3.75, 0.25), (0.3, 2.75), (1.1, 0.6)):
        full = rig.place(x, y, 0.3)
        window = windows.around(_centre_px(rig, x, y))
        assert window.x0 % ALIGN == 0 and window.y0 % ALIGN == 0
        read = cv2.cvtColor(windows.render(rig.data, window), cv2.COLOR_RGB2GRAY).astype(int)
        close = np.abs(read - window.crop(full).astype(int)) <= 2
        assert close.mean() >= 0.99, (x, y, close.mean())


def test_the_window_follows_the_robot_and_decodes_as_the_full_frame():
    """Across the arena and at its edges the tag lies inside its window, and the window's decode is the full
    frame's to a hundredth of a millimetre."""
    rig = Rig()
    windows = _windows(rig)
    for x, y, theta in [*poses(8, seed=5), (0.2, 0.2, 1.0), (3.8, 2.8, -2.0), (3.8, 0.2, 0.5)]:
        full = rig.place(x, y, theta)
        window = windows.around(_centre_px(rig, x, y))
        corners = rig.pinhole.project(rig.tag_corners_world())
        assert (corners >= [window.x0, window.y0]).all() and (
            corners < [window.x0 + window.width, window.y0 + window.height]
        ).all()
        frame = np.zeros_like(full)
        window.crop(frame)[:] = cv2.cvtColor(windows.render(rig.data, window), cv2.COLOR_RGB2GRAY)
        rig.detector.since_decode = 0
        from_window = rig.detector.detect(frame, (x, y), search=False)
        rig.detector.since_decode = 0
        from_full = rig.detector.detect(full, (x, y))
        assert from_window is not None and from_full is not None
        assert np.hypot(*(from_window.pose[:2] - from_full.pose[:2])) < 1e-5


def test_a_lost_tag_falls_back_to_a_full_frame_and_is_reacquired():
    """The robot carried 40 cm while the estimate stays put: the window at the prediction misses it, the frame
    is read whole, and the tag is found where it now is."""
    simulation = Simulation(short_scenario())
    simulation.reset(0)
    for _ in range(20):
        simulation.step()
    windows_before = simulation.lane.frames.windows
    assert windows_before > 0.8 * simulation.lane.frames.frames
    root = simulation.ids.qpos_root
    simulation.data.qpos[root + 1] += 0.4
    simulation.data.qvel[:] = 0.0
    mujoco.mj_forward(simulation.model, simulation.data)
    frames, detected, windows = (
        simulation.lane.frames.frames,
        simulation.lane.frames.detected,
        simulation.lane.frames.windows,
    )
    simulation.lane.frames.next_frame = simulation.data.time  # a frame at the next physics step
    simulation.step()
    assert simulation.lane.frames.frames == frames + 1 and simulation.lane.frames.detected == detected + 1
    assert simulation.lane.frames.windows == windows  # read whole, not as a window
    position_error, _ = simulation.lane.frames.estimate_errors[-1]
    assert position_error < 0.5e-3
    simulation.close()


def test_windows_and_full_frames_land_in_the_recording(short_run):
    """/world/camera/window holds every window read; /world/camera/image the full frames at record_fps."""
    import rrd

    out, summary = short_run
    path = out / "run.rrd"
    assert rrd.rows_with(path, "/world/camera/window", "EncodedImage:blob") > 0.9 * summary["pose_estimate"]["frames"]
    expected = math.floor(summary["sim_time_s"] * 2.0) + 1
    assert abs(rrd.rows_with(path, "/world/camera/image", "EncodedImage:blob") - expected) <= 1
    # Each window sits under a pinhole of the camera's focal lengths whose principal point is moved by the
    # window's aligned offset, so the viewer puts it where it was read in the full image.
    full = None
    for chunk in rrd.chunks(path):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if chunk.entity_path == "/world/camera/image" and "Pinhole:image_from_camera" in names:
            full = np.array(batch.column(names.index("Pinhole:image_from_camera")).to_pylist()[0][0]).reshape(3, 3).T
    assert full is not None
    windows = []
    for chunk in rrd.chunks(path):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if chunk.entity_path == "/world/camera/window" and "Pinhole:image_from_camera" in names:
            matrices = batch.column(names.index("Pinhole:image_from_camera")).to_pylist()
            windows += [np.array(m[0]).reshape(3, 3).T for m in matrices]
    assert len(windows) > 1
    for K in windows:
        offset = full[:2, 2] - K[:2, 2]
        assert np.allclose(K[[0, 1], [0, 1]], full[[0, 1], [0, 1]]) and K[2, 2] == 1.0
        assert np.allclose(offset % ALIGN, 0.0) and (offset >= 0).all()


@pytest.mark.parametrize("camera", [{}, {"distortion": [-0.2, 0.0, 0.0, 0.0, 0.0]}], ids=["pinhole", "barrel lens"])
def test_a_recorded_frame_is_the_full_render(camera):
    """The recording's full frame, the static scene with the robot's window rendered over it, against a full render
    of the same state: grey levels within 2 on at least 99.9 % of the frame, the robot whole in it, in the middle,
    at the edges and corners, and half out of the image; placed through a planar pose as well."""
    rig = Rig(camera=camera)
    backdrop = Backdrop(rig.camera, rig.ids.qpos_root, rig.params.circumscribed_radius, rig.params.plate_height)
    for x, y, theta in ((2.0, 1.5, 0.3), (0.15, 1.5, 2.0), (3.85, 0.15, -1.0), (0.3, 2.75, 3.0), (4.05, 1.0, 0.0)):
        full = rig.place(x, y, theta)
        for composite in (backdrop.render(rig.data), backdrop.render(rig.data, np.array([x, y, theta]))):
            gray = cv2.cvtColor(composite, cv2.COLOR_RGB2GRAY).astype(int)
            close = np.abs(gray - full.astype(int)) <= 2
            # The robot's own pixels (where the full render is not the static scene) count on their own: all there.
            robot = np.abs(full.astype(int) - cv2.cvtColor(backdrop.scene, cv2.COLOR_RGB2GRAY)) > 2
            assert robot.sum() > 100 or x > 4.0, (x, y, robot.sum())
            assert close.mean() >= 0.999 and close[robot].mean() >= 0.99, (x, y, close.mean(), close[robot].mean())


@pytest.mark.parametrize("camera", [{}, {"distortion": [-0.2, 0.0, 0.0, 0.0, 0.0]}], ids=["pinhole", "barrel lens"])
def test_a_frame_recorded_at_a_windows_instant_is_the_window_over_the_static_scene(camera, monkeypatch):
    """With no exposure, the frame to record shows the instant the decoder's window does: on a frame the decoder
    decodes there (not one it tracks, which reads the tag's surroundings only), the window is pasted over the
    static scene, nothing else rendered, and the result is the full render (grey levels within 2 on 99.9 % of the
    frame, and on 99 % of the robot's own pixels)."""
    simulation = Simulation(short_scenario(camera=camera))
    simulation.reset(0)
    for _ in range(20):
        simulation.step()
    capture = simulation.capture.capture
    capture.detector.since_decode = capture.detector.config.verify_every  # due to be decoded again

    def rendered_again(*_):
        raise AssertionError("the robot's window was rendered again")

    monkeypatch.setattr(capture.backdrop, "render", rendered_again)
    job = FrameJob(
        qpos=simulation.data.qpos.copy(),
        exposure_poses=np.zeros((0, 3)),
        still_pose=None,
        predicted=simulation.estimator.pose.copy(),
        lost=False,
        record=True,
    )
    result = capture.capture(job)
    assert result.found is not None and result.window is not None and result.full is not None
    full = cv2.cvtColor(capture.camera.render(capture.data), cv2.COLOR_RGB2GRAY).astype(int)
    close = np.abs(cv2.cvtColor(result.full[0], cv2.COLOR_RGB2GRAY).astype(int) - full) <= 2
    robot = np.abs(full - cv2.cvtColor(capture.backdrop.scene, cv2.COLOR_RGB2GRAY)) > 2
    assert robot.sum() > 100
    assert close.mean() >= 0.999 and close[robot].mean() >= 0.99, (close.mean(), close[robot].mean())
    simulation.close()


def _reads(capture, monkeypatch) -> list:
    """Every window the capture reads from now on: (window, grey read, what was found)."""
    reads, read = [], capture._read

    def recorded(job, window, **stages):
        found, gray, rgb, seconds = read(job, window, **stages)
        reads.append((window, gray.copy(), found))
        return found, gray, rgb, seconds

    monkeypatch.setattr(capture, "_read", recorded)
    return reads


def _job(simulation: Simulation, predicted: np.ndarray) -> FrameJob:
    return FrameJob(
        qpos=simulation.data.qpos.copy(),
        exposure_poses=np.zeros((0, 3)),
        still_pose=None,
        predicted=predicted,
        lost=False,
        record=False,
    )


def test_a_tracked_frame_reads_only_the_tags_surroundings_and_a_failed_track_the_decoders_window(monkeypatch):
    """A frame to be tracked reads a window just round the tag's expected corners (the edge fit's crop inside it);
    when the track fails (the prediction 1.5 cm off, past the 1 px gate) the same exposure, its read noise
    included, is read over the decoder's window and decoded there."""
    scenario = parse_scenario(scenario_dict(**SHORT, camera={"noise_std": 4.0}), "short.toml")
    simulation = Simulation(scenario)
    simulation.reset(0)
    for _ in range(20):
        simulation.step()
    capture, side = simulation.capture.capture, simulation.capture.capture.windows.side
    reads = _reads(capture, monkeypatch)
    predicted = simulation.estimator.pose.copy()
    assert capture.detector.tracks(predicted)
    result = capture.capture(_job(simulation, predicted))
    ((window, _, _),) = reads
    assert result.found is not None and result.found.tracked and result.window == window
    assert window.width < 0.75 * side and window.height < 0.75 * side
    corners = capture.detector.expected_corners(predicted)
    reach = capture.detector.track_reach_px()
    assert (corners - reach >= [window.x0, window.y0]).all()
    assert (corners + reach < [window.x0 + window.width, window.y0 + window.height]).all()

    reads.clear()
    off = predicted + [0.015, 0.0, 0.0]
    assert capture.detector.tracks(off)
    result = capture.capture(_job(simulation, off))
    (tag, tag_read, tag_found), (whole, whole_read, found) = reads
    assert tag_found is None and found is not None and not found.tracked and result.window == whole
    assert whole.width == side and whole.holds(tag)
    # The same exposure's noise: the two reads agree where they overlap (a fresh draw would differ by ~4 levels
    # nearly everywhere), but for the tag window's border, which the blur-free optics leave alone.
    overlap = whole_read[
        tag.y0 - whole.y0 : tag.y0 - whole.y0 + tag.height, tag.x0 - whole.x0 : tag.x0 - whole.x0 + tag.width
    ]
    assert (np.abs(overlap.astype(int) - tag_read) <= 2).mean() >= 0.99
    simulation.close()
