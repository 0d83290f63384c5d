"""Physical ranges on configuration fields: each number's interval and the reason for it, checked on construction.

A field declared `bounded(default, lo, hi, why)` carries its range in its metadata; `check_bounds(config)`
(called from each config's __post_init__) refuses a value outside it, so a scenario file and a caller of the
API meet the same rules, and the README's table of ranges is read from the same place.
"""

import dataclasses
import math
from typing import Any


class BoundsError(ValueError):
    """A configuration value outside its range; `field` names it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.problem = message


def bounded(default: Any, lo: float, hi: float, why: str, *, open_lo: bool = False, open_hi: bool = False) -> Any:
    """A dataclass field whose value must lie in [lo, hi] ((lo, ...] with open_lo, [..., hi) with open_hi)."""
    return dataclasses.field(default=default, metadata={"range": (lo, hi, open_lo, open_hi), "why": why})


def describe(lo: float, hi: float, open_lo: bool, open_hi: bool) -> str:
    return f"{'(' if open_lo else '['}{lo:g}, {hi:g}{')' if open_hi else ']'}"


def check_bounds(config: Any) -> None:
    """Raise BoundsError for the first field of config outside its declared range."""
    for f in dataclasses.fields(config):
        if "range" not in f.metadata:
            continue
        value = getattr(config, f.name)
        lo, hi, open_lo, open_hi = f.metadata["range"]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise BoundsError(f.name, f"must be a finite number, not {value!r}")
        below = value <= lo if open_lo else value < lo
        above = value >= hi if open_hi else value > hi
        if below or above:
            raise BoundsError(
                f.name, f"must lie in {describe(lo, hi, open_lo, open_hi)} ({f.metadata['why']}), not {value:g}"
            )


def ranges(config_type: type) -> list[tuple[str, str, str]]:
    """(field, interval, reason) of every bounded field of a config class."""
    rows = []
    for f in dataclasses.fields(config_type):
        if "range" in f.metadata:
            rows.append((f.name, describe(*f.metadata["range"]), f.metadata["why"]))
    return rows
