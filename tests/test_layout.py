"""The house's walls: each wing of sim/ imports only the wings below it, no module imports in a circle, and no
import hides inside a function to dodge one."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "sim"
# Each wing's floor; a wing may import a lower floor, never its own floor's other wings or a higher one.
FLOORS = {
    "errors": 0,
    "env": 0,
    "camera": 1,
    "world": 2,
    "control": 3,
    "links": 3,
    "outputs": 3,
    "scenario": 4,
    "loop": 5,
    "experiments": 6,
    "gym": 6,
    "cli": 7,
}
# Where an import inside a function is the point: the CLI imports the simulator under its signal handlers, and
# the lazy faces load a module when one of its names is asked for.
LAZY = {"sim.cli", "sim", "sim.loop"}


def modules() -> dict[str, Path]:
    """Every module of sim/ and planner/ by its dotted name."""
    found = {}
    for package in ("sim", "planner"):
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def imports(path: Path, *, nested: bool) -> set[str]:
    """The project modules a file imports: at module level, or (nested) inside functions."""
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Import | ast.ImportFrom) or (node.col_offset > 0) != nested:
            continue
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        else:
            targets = [f"{node.module}.{alias.name}" for alias in node.names] + [node.module or ""]
        names |= {t for t in targets if t.split(".")[0] in ("sim", "planner")}
    return names


def resolve(name: str, known: dict[str, Path]) -> str | None:
    """The module a dotted import name lands in (`sim.world.build.build_model` -> `sim.world.build`)."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def wing(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "sim" and len(parts) > 1 else None


def graph() -> dict[str, set[str]]:
    known = modules()
    return {
        module: {resolve(name, known) for name in imports(path, nested=False)} - {None, module}
        for module, path in known.items()
    }


def test_sims_top_level_holds_only_the_face_the_cli_and_the_floor():
    assert sorted(p.name for p in SIM.glob("*.py")) == ["__init__.py", "cli.py", "env.py", "errors.py"]
    assert {p.name for p in SIM.iterdir() if p.is_dir() and not p.name.startswith("__")} == set(FLOORS) - {
        "errors",
        "env",
        "cli",
    }


def test_every_wing_imports_only_wings_below_it():
    wrong = []
    for module, targets in graph().items():
        here = wing(module)
        for target in targets:
            if module.startswith("planner") and target.startswith("sim"):
                wrong.append(f"{module} -> {target} (planner/ knows nothing of sim/)")
            there = wing(target)
            if here is None or there is None or here == there:
                continue
            if FLOORS[there] >= FLOORS[here]:
                wrong.append(f"{module} (floor {FLOORS[here]}) -> {target} (floor {FLOORS[there]})")
    assert not wrong, "\n".join(wrong)


def test_no_module_imports_in_a_circle():
    edges = graph()
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(module: str, path: list[str]) -> list[str] | None:
        state[module] = 1
        for target in sorted(edges.get(module, ())):
            if target == module.rpartition(".")[0]:
                continue  # a module's own package face, which imports it
            if state.get(target) == 1:
                return [*path, module, target]
            if state.get(target) is None and (cycle := visit(target, [*path, module])):
                return cycle
        state[module] = 2
        return None

    for module in sorted(edges):
        if state.get(module) is None and (cycle := visit(module, [])):
            pytest.fail(" -> ".join(cycle))


def test_no_import_hides_inside_a_function():
    """Optional extras (ray, pyswarms, AprilTag 3) may load late; the project's own modules may not, but where
    laziness is the point."""
    hidden = {
        module: sorted(imports(path, nested=True))
        for module, path in modules().items()
        if module not in LAZY and imports(path, nested=True)
    }
    assert not hidden


# The wings whose faces name their modules and import nothing (loop's is the API's lazy face, gym's registers its
# environment, as Gymnasium asks).
PLAIN_FACES = ("camera", "world", "control", "links", "outputs", "scenario", "experiments")
# No file in sim/ or planner/ is longer than this.
MOST_LINES = 600


def test_each_wing_face_names_the_modules_other_wings_use_and_imports_nothing():
    """A face is thin: importing one module of a wing loads nothing else of it, and the face's __all__ is exactly
    the wing's modules that other wings import."""
    known, wrong = modules(), []
    used: dict[str, set[str]] = {face: set() for face in PLAIN_FACES}
    for module, path in known.items():
        for name in imports(path, nested=False) | imports(path, nested=True):
            target = resolve(name, known)
            if target and wing(target) in used and wing(target) != wing(module) and target.count(".") == 2:
                used[wing(target)].add(target.split(".")[2])
    for face in PLAIN_FACES:
        path = SIM / face / "__init__.py"
        tree = ast.parse(path.read_text())
        if any(isinstance(node, ast.Import | ast.ImportFrom) for node in ast.walk(tree)):
            wrong.append(f"sim/{face}/__init__.py imports")
        listed = next(
            ast.literal_eval(node.value)
            for node in tree.body
            if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "__all__"
        )
        if sorted(listed) != sorted(used[face]):
            wrong.append(f"sim/{face}: __all__ {sorted(listed)}, used by other wings {sorted(used[face])}")
    assert not wrong, "\n".join(wrong)


def test_no_file_in_sim_or_planner_is_over_600_lines():
    long = {
        str(path.relative_to(ROOT)): n
        for package in ("sim", "planner")
        for path in (ROOT / package).rglob("*.py")
        if (n := len(path.read_text().splitlines())) > MOST_LINES
    }
    assert not long


def test_the_layout_check_can_fail():
    """The checks above read real imports: the CLI's own function-level ones are found."""
    assert "sim.loop.experiment.run" not in imports(SIM / "cli.py", nested=False)
    assert any(name.startswith("sim.") for name in imports(SIM / "cli.py", nested=True))


def entity_literals(path: Path) -> list[str]:
    """The string constants in a module that read as a recording's entity path ("/events/..."), docstrings aside."""
    tree = ast.parse(path.read_text())
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    return [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in docstrings
        and len(node.value) > 1
        and node.value[0] == "/"
        and node.value[1].isalpha()
        and " " not in node.value
    ]


def test_the_loop_hands_quantities_to_its_log_and_names_no_entity():
    """Entity paths live with the recording (sim/outputs): the loop calls the Log interface (sim/outputs/log.py) and
    writes none itself; the check finds the one the recording writes."""
    found = {path.name: entity_literals(path) for path in sorted((SIM / "loop").glob("*.py"))}
    assert not {name: paths for name, paths in found.items() if paths}
    assert "/fleet/separation" in entity_literals(SIM / "outputs" / "recording.py")
