"""The camera's image chain: motion blur from renders over the exposure, lens effects, and a decoder that copes."""

import math

import cv2
import mujoco
import numpy as np
import pytest
from conftest import scenario_dict

from sim.camera.optics import vignetting_gain
from sim.loop.capture import FrameJob
from sim.loop.simulation import Simulation
from sim.scenario.parse import parse_scenario
from sim.world.state import true_pose


def blur_width_px(exposure: float, speed: float) -> float:
    """10-90 % width (px) of the plate's leading edge, the robot moving along +x at `speed` during the exposure."""
    scenario = parse_scenario(
        scenario_dict(
            start={"x": 2.0, "y": 1.5, "theta_deg": 0.0},
            camera={"exposure_s": max(exposure, 1e-3)},
            robot={"tag_border_cells": 4},  # a quiet zone wide enough that its outer edge blurs alone
        ),
        "b.toml",
    )
    simulation = Simulation(scenario)
    simulation.reset(0)
    now, pose = simulation.data.time, true_pose(simulation.data, simulation.ids)
    # A straight-line history: the robot was `speed * dt` behind its pose dt seconds ago.
    for dt in np.linspace(0.2, 0.0, 21)[:-1]:
        simulation.lane.state.times.append(now - dt)
        simulation.lane.state.true_poses.append(pose - np.array([speed * dt, 0.0, 0.0]))
    poses = simulation.lane.frames.exposure_poses(exposure) if exposure > 0 else np.zeros((0, 3))
    job = FrameJob(
        qpos=simulation.data.qpos.copy(),
        exposure_poses=poses,
        still_pose=None,
        predicted=None,
        lost=False,
        record=False,
    )
    frame = simulation.capture.capture.rendered(job, None)
    gray = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY).astype(float)
    pinhole, plate = simulation.pinhole, scenario.robot.tag.plate_side_m
    simulation.close()
    # Average rows across the plate's middle, then find the falling edge at its front (+x) side.
    centre = pinhole.project(np.array([[pose[0] - speed * exposure / 2, pose[1], simulation.robot.plate_height]]))[0]
    u, v, half = int(round(centre[0])), int(round(centre[1])), int(pinhole.K[0, 0] * plate / 6)
    profile = gray[v - half // 2 : v + half // 2, u : u + 3 * half].mean(axis=0)
    lo, hi = np.median(profile[-5:]), profile.max()  # the floor, and the white quiet zone
    level = (profile - lo) / (hi - lo)
    # The plate's outer edge is the last fall from bright to dark; its 90 % and 10 % crossings, sub-pixel.
    last_bright = int(np.flatnonzero(level > 0.9)[-1])
    first_dark = last_bright + int(np.flatnonzero(level[last_bright:] < 0.1)[0])
    fall = level[last_bright : first_dark + 1][::-1]  # rising, for np.interp
    positions = np.arange(first_dark, last_bright - 1, -1, dtype=float)
    return float(np.interp(0.1, fall, positions) - np.interp(0.9, fall, positions))


@pytest.fixture(scope="module")
def widths():
    return {(e, v): blur_width_px(e, v) for e, v in [(0.0, 0.0), (0.06, 0.0), (0.03, 0.35), (0.06, 0.35), (0.06, 0.7)]}


def test_motion_blur_grows_with_speed_and_exposure(widths):
    """Still, an exposure blurs nothing; moving, the edge spreads as a box of v T f / Z px does (0.8 of it between
    10 % and 90 %), to within the sharp edge's own width (measured 1.55 / 2.46 / 4.79 px against 1.26 / 2.52 /
    5.04 px)."""
    sharp = widths[(0.0, 0.0)]
    assert widths[(0.06, 0.0)] == pytest.approx(sharp, abs=1.0)
    assert sharp < widths[(0.03, 0.35)] < widths[(0.06, 0.35)] < widths[(0.06, 0.7)]
    px_per_m = 150.0  # the default 640 x 480 camera over 4 x 3 m at the plate's height
    for (exposure, speed), width in widths.items():
        if speed > 0:
            assert abs(width - 0.8 * speed * exposure * px_per_m) <= sharp


def test_vignetting_darkens_the_corners_by_its_fraction():
    gain = vignetting_gain(480, 640, 0.4)
    assert gain[0, 0] == pytest.approx(0.6, abs=1e-5) and gain[-1, -1] == pytest.approx(0.6, abs=1e-5)
    assert gain.max() == pytest.approx(1.0, abs=1e-4) and (np.diff(gain[240, 320:]) <= 0).all()


def test_the_decoder_decodes_a_half_bright_frame_as_a_full_one():
    """Frames scaled to 50 % brightness, with and without a prediction: every pose decoded, within 0.2 mm of
    the full-brightness decode of the same frame."""
    scenario = parse_scenario(scenario_dict(), "d.toml")
    simulation = Simulation(scenario)
    simulation.reset(0)
    model, data, ids = simulation.model, simulation.data, simulation.ids
    rng = np.random.default_rng(5)
    gaps = []
    for _ in range(20):
        x, y, theta = rng.uniform([0.3, 0.3, -math.pi], [3.7, 2.7, math.pi])
        data.qpos[ids.qpos_root : ids.qpos_root + 7] = [
            x,
            y,
            data.qpos[ids.qpos_root + 2],
            math.cos(theta / 2),
            0,
            0,
            math.sin(theta / 2),
        ]
        mujoco.mj_forward(model, data)
        gray = cv2.cvtColor(simulation.camera.render(data), cv2.COLOR_RGB2GRAY)
        half = (gray // 2).astype(np.uint8)
        for prediction in (None, np.array([x + 0.01, y - 0.01])):
            full = simulation.detector.detect(gray, prediction)
            dim = simulation.detector.detect(half, prediction)
            assert full is not None and dim is not None
            gaps.append(np.hypot(*(full.pose[:2] - dim.pose[:2])))
    simulation.close()
    assert max(gaps) <= 2e-4
