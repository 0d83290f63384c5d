"""Mutated scenarios for the fuzz tests: deleted keys, swapped types, extreme numbers, garbage bytes, odd file kinds.

Each case is made from a seeded generator, so a failing case is named by its index and reproduces.
"""

import copy
import json
import math
import os
import tomllib
from pathlib import Path

import numpy as np
from conftest import CALIBRATION_YAML

from sim.scenario.parse import SCENARIOS_DIR

EXTREMES = [0, -1, 1, 2**70, -(2**70), 1e-12, 1e12, 1e308, -1e308, math.nan, math.inf, -math.inf, 0.5, 3.0, 1e-7, 1e6]
SWAPS = ["text", True, [], [1, 2], {"x": 1}, 7, -3.5]
UNKNOWN = ["colour", "speed", "x", "kind", "tolerance_m", "size"]


def seeds() -> list[dict]:
    """The valid documents mutations start from: the shipped scenarios with a few optional tables added."""
    docs = [tomllib.loads(path.read_text()) for path in sorted(SCENARIOS_DIR.glob("*.toml"))]
    extra = copy.deepcopy(docs[0])
    extra.update(
        camera={"width": 640, "height": 480, "fps": 30.0, "noise_std": 2.0},
        planner={"waypoints": 4, "pso": {"particles": 20, "iterations": 30}},
        controller={"cruise_speed": 0.3, "kind": "pure_pursuit"},
        sim={"timestep": 0.002},
        robot={"tag_id": 3},
        goal={**extra["goal"], "tolerance_m": 0.02},
    )
    return docs + [extra]


def to_toml(doc: dict) -> str:
    """A TOML text for a document of tables, arrays of tables and scalars (enough for scenarios)."""
    lines = [f"{key} = {_value(value)}" for key, value in doc.items() if not _is_table(value)]
    for key, value in doc.items():
        if isinstance(value, dict):
            lines += _table(key, value)
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                lines.append(f"[[{key}]]")
                lines += [f"{k} = {_value(v)}" for k, v in item.items() if not isinstance(v, dict)]
    return "\n".join(lines) + "\n"


def _is_table(value) -> bool:
    return isinstance(value, dict) or (
        isinstance(value, list) and value != [] and all(isinstance(v, dict) for v in value)
    )


def _table(name: str, table: dict) -> list[str]:
    lines = [f"[{name}]"] + [f"{k} = {_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    for k, v in table.items():
        if isinstance(v, dict):
            lines += _table(f"{name}.{k}", v)
    return lines


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def _paths(doc, prefix=()) -> list[tuple]:
    """Every key path in a document, tables and arrays included."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else []
    for key, value in items:
        out.append(prefix + (key,))
        out += _paths(value, prefix + (key,))
    return out


def _get_parent(doc, path):
    for key in path[:-1]:
        doc = doc[key]
    return doc


def mutate(doc: dict, rng: np.random.Generator) -> dict:
    """One to three mutations of a copy of doc; a third of them only nudge a number."""
    doc = copy.deepcopy(doc)
    for _ in range(int(rng.integers(1, 4))):
        paths = _paths(doc)
        if not paths:
            break
        path = paths[int(rng.integers(len(paths)))]
        parent, key = _get_parent(doc, path), path[-1]
        kind = int(rng.integers(6))
        value = parent[key]
        if kind >= 4 and isinstance(value, int | float) and not isinstance(value, bool):
            # Nudged, not broken: most such documents stay valid and go on to plan and run.
            scaled = value * float(rng.uniform(0.5, 1.5))
            parent[key] = int(scaled) if isinstance(value, int) else scaled
        elif kind == 0:
            del parent[key]
        elif kind == 1:
            parent[key] = SWAPS[int(rng.integers(len(SWAPS)))]
        elif kind == 2:
            parent[key] = EXTREMES[int(rng.integers(len(EXTREMES)))]
        elif isinstance(parent, dict):
            parent[UNKNOWN[int(rng.integers(len(UNKNOWN)))]] = EXTREMES[int(rng.integers(len(EXTREMES)))]
    return doc


def garbage(text: str, rng: np.random.Generator) -> bytes:
    """The text cut short, with random bytes spliced in, or bytes alone."""
    data = text.encode()
    kind = int(rng.integers(3))
    if kind == 0:
        return data[: int(rng.integers(len(data)))]
    if kind == 1:
        at = int(rng.integers(len(data)))
        return data[:at] + rng.bytes(int(rng.integers(1, 40))) + data[at:]
    return rng.bytes(int(rng.integers(0, 400)))


def odd_files(folder: Path) -> list[str]:
    """Paths that are not scenario files: a folder, a FIFO, devices, a dangling and a looping link, an empty file."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "a_folder.toml").mkdir(exist_ok=True)
    fifo = folder / "fifo.toml"
    if not fifo.exists():
        os.mkfifo(fifo)
    (folder / "empty.toml").write_bytes(b"")
    (folder / "nul.toml").write_bytes(b'name = "a\x00b"\n')
    for name, target in (("dangling.toml", "nowhere.toml"), ("loop.toml", "loop.toml")):
        if not (folder / name).is_symlink():
            (folder / name).symlink_to(target)
    return [str(p) for p in sorted(folder.iterdir())] + ["/dev/zero", "/dev/null", "/dev/urandom", "x" * 5000, ""]


# A user's plug-ins that misbehave every way a plug-in can, for scenarios that name them (`kind = "mine:..."`).
PLUGINS = """
import math, sys
import numpy as np

class Straight:
    def plan(self, problem, rng):
        return np.array([problem.start[:2], problem.goal[:2]])

class PlanRaises:
    def plan(self, problem, rng):
        raise ZeroDivisionError("planned badly")

class PlanExits:
    def plan(self, problem, rng):
        sys.exit(0)

class PlanNothing:
    def plan(self, problem, rng):
        return "a path"

class PlanNaN:
    def plan(self, problem, rng):
        return np.full((3, 2), math.nan)

class PlanArity:
    def plan(self, problem):
        return None

class Drive:
    done = False
    def reset(self, path, goal):
        self.k = 0
    def step(self, estimate, t):
        self.k += 1
        return self.command() if self.k > 3 else (0.1, 0.0)

class StepRaises(Drive):
    def command(self):
        raise KeyError("lost")

class StepExits(Drive):
    def command(self):
        raise SystemExit(0)

class StepNone(Drive):
    def command(self):
        return None

class StepInf(Drive):
    def command(self):
        return math.inf, 0.0

class StepHuge(Drive):
    def command(self):
        return 1e308, -1e308

class ResetRaises(Drive):
    def reset(self, path, goal):
        raise RuntimeError("no reset")

class NoStep:
    done = False
    def reset(self, path, goal):
        pass

class ExplodesOnImport:
    def __init__(self):
        raise SystemExit(3)
"""
PLANNER_KINDS = [
    "mine:Straight",
    "mine:PlanRaises",
    "mine:PlanExits",
    "mine:PlanNothing",
    "mine:PlanNaN",
    "mine:PlanArity",
    "mine:Nope",
    "nosuchmodule:X",
    "mine:ExplodesOnImport",
]
CONTROLLER_KINDS = [
    "mine:StepRaises",
    "mine:StepExits",
    "mine:StepNone",
    "mine:StepInf",
    "mine:StepHuge",
    "mine:ResetRaises",
    "mine:NoStep",
    "mine:ExplodesOnImport",
]
# Scenarios that name a calibration file get a mutated copy of conftest's.
YAML_EXTREMES = ["0.", "-1.", "1e-300", "1e300", ".Inf", "-.Inf", ".NaN", "abc", "[ 1., 2. ]", ""]


def mutated_calibration(rng: np.random.Generator) -> str:
    """The calibration file with one to three of its numbers, lines or matrix sizes broken."""
    lines = CALIBRATION_YAML.splitlines()
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(2, len(lines)))
        kind = int(rng.integers(3))
        if kind == 0:
            del lines[i]
        else:
            head, sep, tail = lines[i].partition(":")
            numbers = tail.replace("[", " ").replace("]", " ").replace(",", " ").split()
            if sep and numbers:
                old = numbers[int(rng.integers(len(numbers)))]
                lines[i] = head + sep + tail.replace(old, YAML_EXTREMES[int(rng.integers(len(YAML_EXTREMES)))], 1)
    return "\n".join(lines) + "\n"


def with_plugin_or_calibration(doc: dict, folder: Path, i: int, rng: np.random.Generator) -> dict:
    """A valid document that names a misbehaving plug-in, or a mutated calibration file, beside the case."""
    doc = copy.deepcopy(doc)
    (folder / "mine.py").write_text(PLUGINS)
    kind = int(rng.integers(3))
    if kind == 0:
        doc["planner"] = {**doc.get("planner", {}), "kind": PLANNER_KINDS[int(rng.integers(len(PLANNER_KINDS)))]}
    elif kind == 1:
        doc["planner"] = {**doc.get("planner", {}), "kind": "mine:Straight"}
        doc["obstacles"] = []
        doc["controller"] = {
            **doc.get("controller", {}),
            "kind": CONTROLLER_KINDS[int(rng.integers(len(CONTROLLER_KINDS)))],
        }
    else:
        (folder / f"cam_{i:03d}.yaml").write_text(mutated_calibration(rng))
        camera = {k: v for k, v in doc.get("camera", {}).items() if k in ("fps", "noise_std")}
        doc["camera"] = {**camera, "calibration": f"cam_{i:03d}.yaml"}
    return doc


def cases(count: int, folder: Path, seed: int = 0) -> list[str]:
    """count scenario paths to feed the CLI: mostly mutated documents, some naming a misbehaving plug-in or a
    broken calibration file, some garbage, then every odd file kind."""
    rng = np.random.default_rng(seed)
    docs = seeds()
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        doc = docs[int(rng.integers(len(docs)))]
        path = folder / f"case_{i:03d}.toml"
        draw = rng.random()
        if draw < 0.65:
            path.write_text(to_toml(mutate(doc, rng)))
        elif draw < 0.85:
            path.write_text(to_toml(with_plugin_or_calibration(doc, folder, i, rng)))
        else:
            path.write_bytes(garbage(to_toml(doc), rng))
        paths.append(str(path))
    return paths + odd_files(folder / "odd")
