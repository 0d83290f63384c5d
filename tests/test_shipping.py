"""A run shipped as data (sim/experiments/shipping.py, what `sweep --engine ray` sends each task): packed on the
driver, the driver's folder then deleted, run in another folder from the shipment alone, and delivered under --out
whole; its summary is the run's made from the files in place, and the calibration is named as the driver knows it."""

import json
import os
import shutil

from conftest import CALIBRATION_YAML, timeless
from test_faults import SHORT_TOML

from sim.experiments.runner import RunSpec, run_one
from sim.experiments.shipping import deliver, pack, run_shipped

# A controller of the user's, beside the scenario: pure pursuit under another name.
MODULE = """
from sim.control.pure_pursuit import PurePursuitController
from sim.control.samson import ControllerConfig


class Mine(PurePursuitController):
    def __init__(self):
        super().__init__(ControllerConfig(kind="pure_pursuit"))
"""


def test_a_shipped_run_needs_nothing_of_the_drivers_and_is_the_run_in_place(tmp_path, monkeypatch):
    driver = tmp_path / "driver"
    driver.mkdir()
    (driver / "short.toml").write_text(SHORT_TOML)
    (driver / "mine.py").write_text(MODULE)
    (tmp_path / "lab.yaml").write_text(CALIBRATION_YAML)  # outside the scenario's folder
    overrides = {"controller.kind": "mine:Mine", "camera.calibration": str(tmp_path / "lab.yaml")}
    spec = RunSpec(
        id="short_s1", scenario=str(driver / "short.toml"), seed=1, overrides=overrides, out=str(tmp_path / "in_place")
    )
    in_place = run_one(spec)
    assert in_place.status == "ok", in_place.reason
    shipment = pack(RunSpec(**{**spec.__dict__, "out": str(tmp_path / "sweep" / "runs" / "short_s1")}))
    assert sorted(shipment.files) == ["calibration/lab.yaml", "mine.py", "short.toml"]
    shipped = tmp_path / "shipped"
    shutil.copytree(driver, shipped)
    shutil.rmtree(driver)
    os.remove(tmp_path / "lab.yaml")
    elsewhere = tmp_path / "worker"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    returned = run_shipped(shipment)
    assert returned.record.status == "ok", returned.record.reason
    assert sorted(returned.files) == ["summary.json"] and not any(elsewhere.iterdir())
    deliver(returned)
    folder = tmp_path / "sweep" / "runs" / "short_s1"
    assert sorted(p.name for p in (tmp_path / "sweep" / "runs").iterdir()) == ["short_s1"]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["calibration"]["source"] == str(tmp_path / "lab.yaml")
    assert timeless(summary) == timeless(in_place.summary) == timeless(returned.record.summary)
