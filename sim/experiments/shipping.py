"""A run's whole input as data, and its outputs back as data: how `diffbot sweep --engine ray` runs on a cluster
that shares nothing with the driver but Ray itself.

The driver packs each run (`pack`): the scenario file's text, the calibration file it names, the plug-in modules
beside it that its planner and controller kinds name, and its --set values. A worker (`run_shipped`) writes them
into a folder of its own, runs the run there as the local engine does (a process of its own), and hands back every
file the run wrote (summary.json; run.rrd and plan.png with --record full; the bag with --rosbag). The driver
(`deliver`) writes them under the run's folder in --out, whole: into a folder beside it first, then renamed.

A node needs only diffbot installed (with the extras the runs use); no path of the driver's is read on it.
"""

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from sim.control.plugins import REFERENCE
from sim.experiments.runner import RunRecord, RunSpec, run_one
from sim.outputs.folder import SUMMARY
from sim.scenario.parse import CALIBRATION_SOURCES, load_scenario

# Where a calibration file from outside the scenario's folder goes in the worker's copy.
SHIPPED_CALIBRATION = "calibration"


@dataclass(frozen=True)
class Shipment:
    """One run as data: the spec as the driver knows it, the scenario's file name in the bundle, every file the
    run reads (path relative to the bundle: bytes), and --set values the bundle adds (a calibration moved in)."""

    spec: RunSpec
    scenario: str
    files: dict[str, bytes]
    overrides: dict = field(default_factory=dict)
    calibration: str | None = None  # the calibration's path as the driver knows it (its summary names that)
    calibration_name: str = ""  # and in the bundle


@dataclass(frozen=True)
class Returned:
    """What a worker hands back: the run's record, and every file it wrote (path relative to its folder: bytes)."""

    record: RunRecord
    files: dict[str, bytes]


def pack(spec: RunSpec) -> Shipment:
    """The run's input, read on the driver: the scenario file and what it names beside it."""
    path = Path(spec.scenario)
    scenario = load_scenario(spec.scenario, spec.overrides)
    base = path.parent
    files = {path.name: path.read_bytes()}
    kinds = [scenario.planner.kind, scenario.controller.kind]
    kinds += [kind for robot in scenario.robots for kind in (robot.planner_kind, robot.controller_kind) if kind]
    for kind in kinds:
        match = REFERENCE.match(kind)
        module = base / (match["module"].replace(".", "/") + ".py") if match else None
        if module is not None and module.is_file():
            files[module.relative_to(base).as_posix()] = module.read_bytes()
    overrides, calibration, name = {}, None, ""
    if scenario.camera.calibration not in CALIBRATION_SOURCES:
        calibration = scenario.camera.calibration
        where = Path(calibration)
        try:
            name = where.relative_to(base.resolve()).as_posix()
        except ValueError:  # outside the scenario's folder: moved in beside it, and the key pointed there
            name = f"{SHIPPED_CALIBRATION}/{where.name}"
            overrides["camera.calibration"] = name
        files[name] = where.read_bytes()
    return Shipment(
        spec=spec, scenario=path.name, files=files, overrides=overrides, calibration=calibration, calibration_name=name
    )


def run_shipped(shipment: Shipment) -> Returned:
    """On a worker: the run in a folder of its own, from the shipment alone; its record and outputs as data."""
    with tempfile.TemporaryDirectory(prefix="diffbot-run-") as scratch:
        bundle, out = Path(scratch) / "in", Path(scratch) / "out"
        for name, data in shipment.files.items():
            target = bundle / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        spec = shipment.spec
        here = replace(
            spec,
            scenario=str(bundle / shipment.scenario),
            out=str(out),
            overrides={**spec.overrides, **shipment.overrides},
        )
        record = run_one(here)
        files = {}
        if out.is_dir():
            for path in sorted(out.rglob("*")):
                if path.is_file():
                    files[path.relative_to(out).as_posix()] = path.read_bytes()
        summary = record.summary
        if summary is not None and shipment.calibration is not None:
            copy = str((bundle / shipment.calibration_name).resolve())
            summary = _named_as_driver(summary, copy, shipment.calibration)
            files[SUMMARY] = _json(summary)
    return Returned(record=replace(record, spec=spec, summary=summary), files=files)


def deliver(returned: Returned) -> None:
    """On the driver: the run's files under its folder, whole (written beside it, then renamed into place; what an
    earlier, unfinished try left there is replaced)."""
    folder = Path(returned.record.spec.out)
    folder.parent.mkdir(parents=True, exist_ok=True)
    incoming = folder.with_name(f".{folder.name}.incoming")
    shutil.rmtree(incoming, ignore_errors=True)
    for name, data in returned.files.items():
        target = incoming / name
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(target, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
    shutil.rmtree(folder, ignore_errors=True)
    if returned.files:
        os.replace(incoming, folder)


def _named_as_driver(document, copy: str, original: str):
    """The summary with the calibration's path as the driver knows it wherever it names the worker's copy."""
    if isinstance(document, dict):
        return {k: _named_as_driver(v, copy, original) for k, v in document.items()}
    if isinstance(document, list):
        return [_named_as_driver(v, copy, original) for v in document]
    return original if document == copy else document


def _json(document: dict) -> bytes:
    return (json.dumps(document, indent=2, allow_nan=False) + "\n").encode()
