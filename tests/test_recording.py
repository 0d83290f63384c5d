"""The run's .rrd read back with the Rerun SDK: contract entities, one image per frame, blueprint, complete on interrupt."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rrd
from conftest import short_scenario

import sim.loop.lane
from sim.loop.experiment import run
from sim.loop.planning import plan_scenario

CONTRACT_ENTITIES = {
    "/world/obstacles",
    "/world/plan",
    "/world/robot/true",
    "/world/robot/estimated",
    "/world/robot/fused",
    "/world/camera",
    "/world/camera/image",
    "/motors/left/voltage",
    "/motors/left/current",
    "/motors/left/speed",
    "/motors/right/voltage",
    "/motors/right/current",
    "/motors/right/speed",
    "/planner/pso/gbest_cost",
    "/planner/pso/particles",
}
MOTOR_SERIES = [
    f"/motors/{side}/{q}" for side in ("left", "right") for q in ("voltage", "current", "speed", "speed_setpoint")
]


def rerun_cli() -> str:
    """The `rerun` executable of the pinned SDK, beside this interpreter."""
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.exists() else shutil.which("rerun")


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)


def test_contract_entities_and_blueprint_are_in_the_file(short_run):
    out, _ = short_run
    path = out / "run.rrd"
    assert CONTRACT_ENTITIES <= rrd.entities(path)
    assert rrd.has_blueprint(path)


def test_every_frame_is_in_the_recording(short_run):
    """A window or a full image for each frame the decoder read, a true pose for each, an estimate per decode."""
    out, summary = short_run
    rows = rrd.temporal_rows(out / "run.rrd")
    estimate = summary["pose_estimate"]
    assert rrd.rows_with(out / "run.rrd", "/world/camera/window", "EncodedImage:blob") == estimate["windows"]
    assert rows["/world/camera/image"] >= estimate["frames"] - estimate["windows"]
    assert rows["/world/robot/true"] == summary["pose_estimate"]["frames"]
    assert rows["/world/robot/estimated"] == summary["pose_estimate"]["detected"]
    # The estimate the controller used at each control step (100 Hz), from the first decoded frame on (the first
    # frame, decoded before the first control step), with the filter's uncertainty.
    assert abs(rows["/world/robot/fused"] - summary["sim_time_s"] * 100) <= 1
    _, spread = rrd.scalars(out / "run.rrd", "/estimate/fused_position_std")
    assert len(spread) == rows["/world/robot/fused"] and 0 < spread.max() < 0.005


def test_each_measurement_is_recorded_when_it_arrives_with_its_age_since_exposure(tmp_path):
    """With 60 ms of latency and a 20 ms exposure, every decoded pose reaches the estimator 60 ms after its
    exposure ends (to one 2 ms physics step), 70 ms after the mid-exposure it is stamped with, and the recording
    says so at the arrival; only the poses still in flight when the run ends (at most 60 ms of frames) are not."""
    camera = {"latency_s": 0.06, "exposure_s": 0.02}
    summary = run(short_scenario(camera=camera), seed=1, out=tmp_path).summary
    steps, ages = rrd.scalars(tmp_path / "run.rrd", "/estimate/measurement_age")
    assert summary["pose_estimate"]["detected"] - 2 <= len(ages) <= summary["pose_estimate"]["detected"]
    assert ages.min() >= 0.07 - 1e-9 and ages.max() <= 0.07 + 0.002 + 1e-9


def test_motor_series_have_one_value_per_control_step(short_run):
    """Every motor series holds the wheel loop's steps 0..N-1, N = sim time / 2 ms."""
    out, summary = short_run
    expected = round(summary["sim_time_s"] / 0.002)
    for entity in MOTOR_SERIES:
        steps, _ = rrd.scalars(out / "run.rrd", entity)
        assert len(steps) == pytest.approx(expected, abs=1)
        assert (steps == range(len(steps))).all()


def test_pso_convergence_is_on_its_own_timeline(short_run):
    """The recorded best-cost series is the run's plan's own history, iteration for iteration."""
    out, summary = short_run
    steps, costs = rrd.scalars_on(out / "run.rrd", "/planner/pso/gbest_cost", "pso_iter")
    history = plan_scenario(short_scenario(), seed=1).cost_history
    assert list(steps) == list(range(len(history))) and np.allclose(costs, history, rtol=1e-6)


def test_rrd_verify_passes(short_run):
    out, _ = short_run
    result = verify(out / "run.rrd")
    assert result.returncode == 0, result.stdout + result.stderr


def test_interrupted_run_leaves_a_complete_recording_and_no_summary(tmp_path, monkeypatch):
    """Ctrl-C in the middle of the loop: the stream is closed, the file verifies, no summary claims success."""
    calls = {"n": 0}
    real = sim.loop.lane.Lane.after_step

    def interrupt_later(lane):
        calls["n"] += 1
        if calls["n"] == 600:
            raise KeyboardInterrupt
        return real(lane)

    monkeypatch.setattr(sim.loop.lane.Lane, "after_step", interrupt_later)
    scenario = short_scenario()
    with pytest.raises(KeyboardInterrupt):
        run(scenario, seed=1, out=tmp_path)
    assert not (tmp_path / "summary.json").exists() and not (tmp_path / "run.rrd").exists()
    assert verify(tmp_path / "run.interrupted.rrd").returncode == 0
    assert rrd.temporal_rows(tmp_path / "run.interrupted.rrd")["/world/camera/image"] > 0
