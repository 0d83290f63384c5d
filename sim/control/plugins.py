"""Planners and controllers by name: the shipped ones, or a user's `module:attr` (contract protocols below).

A `module:attr` names an object in a module on sys.path, or in `module.py` next to the scenario file;
a class is instantiated with no arguments. Loading is checked when the scenario is read, so a bad name
is bad input that names its key.
"""

import importlib
import importlib.util
import inspect
import re
import sys
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from planner import PlannerConfig
from planner.ompl_planner import INSTALL, OMPLPlanner
from planner.planners import SHIPPED as SHIPPED_PLANNERS
from planner.problem import Problem
from sim.control.pure_pursuit import PurePursuitController
from sim.control.samson import ControllerConfig, PathController
from sim.errors import BadInput, RunFailed

SHIPPED_CONTROLLERS = {"samson": PathController, "pure_pursuit": PurePursuitController}
REFERENCE = re.compile(r"^(?P<module>[A-Za-z_][\w.]*):(?P<attr>[A-Za-z_]\w*(\.[A-Za-z_]\w*)*)$")


@runtime_checkable
class Planner(Protocol):
    """A planner: the path (n, 2) from problem.start to problem.goal, keeping problem.inflation from every obstacle."""

    def plan(self, problem: Problem, rng: np.random.Generator) -> np.ndarray: ...


@runtime_checkable
class Controller(Protocol):
    """A controller: reset with the path (n, 2) and goal pose (3,), then (v m/s, omega rad/s) per estimate (3,).

    In a world that moves each replan's path reaches it through reset() again, or through `follow(path)` when it has
    one (the shipped controllers do: they keep their speed)."""

    done: bool

    def reset(self, path: np.ndarray, goal: np.ndarray) -> None: ...

    def step(self, estimate: np.ndarray, t: float) -> tuple[float, float]: ...


@runtime_checkable
class FrameSink(Protocol):
    """An observer of each camera frame as it reaches the estimator: its exposure time (s) and the corners (4, 2) of
    each tag id decoded in it; closed when the run ends."""

    def frame(self, exposure_time: float, tags: dict[int, np.ndarray]) -> None: ...

    def close(self) -> None: ...


def plugin_name(plugin: object | None, kind: str) -> str:
    """How summaries and messages name a planner or controller: its `kind`, or the class of an object passed in."""
    return kind if plugin is None else type(plugin).__name__


class PluginError(BadInput):
    """A `kind` that names nothing usable; the message says what is wrong with it."""


def make_planner(config: PlannerConfig, base_dir: Path | None = None) -> Planner:
    """The planner that `[planner] kind` names."""
    if config.kind in SHIPPED_PLANNERS:
        return SHIPPED_PLANNERS[config.kind](config)
    if config.kind == "ompl":
        return _ompl_planner(config)
    return _user_object(config.kind, base_dir, "planner", (*SHIPPED_PLANNERS, "ompl"))


def _ompl_planner(config: PlannerConfig) -> Planner:
    """OMPL's planner (planner/ompl_planner.py), an optional extra: its absence is bad input saying how to install."""
    try:
        return OMPLPlanner(config)
    except ImportError:
        raise PluginError(f"'ompl' needs the optional OMPL extra, not installed here: {INSTALL}") from None
    except ValueError as error:
        raise PluginError(str(error)) from None


def make_controller(config: ControllerConfig, base_dir: Path | None = None) -> Controller:
    """The controller that `[controller] kind` names."""
    if config.kind in SHIPPED_CONTROLLERS:
        return SHIPPED_CONTROLLERS[config.kind](config)
    return _user_object(config.kind, base_dir, "controller", SHIPPED_CONTROLLERS)


# Each plug-in's methods and the arguments the testbed calls them with.
INTERFACES = {
    "planner": {"plan": ("problem", "rng")},
    "controller": {"reset": ("path", "goal"), "step": ("estimate", "t")},
}


class PluginFailed(RunFailed):
    """A user's planner or controller that raised, or answered what is not a path or a command: exit 1, naming it."""


def check_interface(plugin: object, name: str, what: str) -> None:
    """PluginError unless `plugin` has the methods of a `what` ("planner" or "controller"), each callable with the
    arguments the testbed passes: checked when it loads, not when the run first calls it."""
    for method, arguments in INTERFACES[what].items():
        function = getattr(plugin, method, None)
        if not callable(function):
            raise PluginError(f"{name!r} is not a {what}: it has no {method}() method")
        try:
            inspect.signature(function).bind(*arguments)
        except TypeError:
            raise PluginError(f"{name!r} is not a {what}: {method}() must take ({', '.join(arguments)})") from None
        except ValueError:  # no signature to read (a builtin): it is called as it is
            pass


def failed(what: str, name: str, error: BaseException) -> PluginFailed:
    """The error that names a plug-in and what it raised."""
    return PluginFailed(f"{what} {name!r} raised {type(error).__name__}: {error}")


def _user_object(reference: str, base_dir: Path | None, what: str, shipped) -> Any:
    match = REFERENCE.match(reference)
    if match is None:
        raise PluginError(f"{reference!r} is neither a shipped {what} ({', '.join(shipped)}) nor 'module:attr'")
    module = _import(match["module"], base_dir)
    target: Any = module
    for name in match["attr"].split("."):
        if not hasattr(target, name):
            raise PluginError(f"{reference!r}: module {match['module']!r} has no attribute {match['attr']!r}")
        target = getattr(target, name)
    if isinstance(target, type):
        try:
            target = target()
        except (Exception, SystemExit) as error:  # a user's constructor may raise anything, exit included
            raise PluginError(f"{reference!r}: {what} class could not be made with no arguments ({error!r})") from None
    check_interface(target, reference, what)
    return target


def _import(name: str, base_dir: Path | None):
    """The module `name`: a file `name.py` beside the scenario first, else from sys.path."""
    if base_dir is not None:
        path = base_dir / (name.replace(".", "/") + ".py")
        if path.is_file():
            key = f"diffbot_user.{path.resolve()}"
            if key in sys.modules:
                return sys.modules[key]
            spec = importlib.util.spec_from_file_location(key, path)
            module = importlib.util.module_from_spec(spec)
            try:
                spec.loader.exec_module(module)
            except (Exception, SystemExit) as error:  # a user's module may raise anything while it loads
                raise PluginError(f"{path}: importing it failed ({type(error).__name__}: {error})") from None
            sys.modules[key] = module
            return module
    try:
        return importlib.import_module(name)
    except ImportError as error:
        raise PluginError(f"cannot import module {name!r} ({error})") from None
    except (Exception, SystemExit) as error:  # a user's module may raise anything while it loads
        raise PluginError(f"importing module {name!r} failed ({type(error).__name__}: {error})") from None
