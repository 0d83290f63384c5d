"""`--set KEY=V1,V2,...`: a scenario's own dotted keys with TOML literal values, applied before validation."""

import copy
import re
import tomllib
from typing import Any

from sim.scenario.model import ScenarioError


def split_values(text: str) -> list[str]:
    """Split at the commas that are not inside brackets, braces or quotes: `1,[2, 3],"a,b"` -> three values."""
    parts, depth, quote, start = [], 0, "", 0
    for i, char in enumerate(text):
        if quote:
            if char == quote and text[i - 1] != "\\":
                quote = ""
        elif char in "\"'":
            quote = char
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
        elif char == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [part.strip() for part in parts]


def literal(text: str, where: str) -> Any:
    """A TOML literal (`0.1`, `true`, `"fused"`, `[1, 2]`) as its Python value."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except (tomllib.TOMLDecodeError, RecursionError):
        raise ScenarioError(f"--set {where}: {text!r} is not a TOML value (strings need quotes: '\"fused\"')") from None


def parse_set(option: str) -> tuple[str, list[Any]]:
    """`KEY=V1,V2` -> (KEY, [values]); ScenarioError if it is not of that form."""
    key, sep, values = option.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip() or any(not part for part in key.split(".")):
        raise ScenarioError(f"--set {option!r}: must be KEY=VALUE[,VALUE...] with a dotted scenario key")
    return key, [literal(text, key) for text in split_values(values)]


def apply(raw: dict, overrides: dict[str, Any]) -> dict:
    """A copy of a decoded scenario document with each dotted key set; tables on the way are made as needed, and
    `name[i]` reaches the i-th table of an array of them (`robots[1].goal.x`, a fleet's second robot)."""
    document = copy.deepcopy(raw)
    for key, value in overrides.items():
        *tables, last = key.split(".")
        for part in (*tables, last):
            if ("[" in part or "]" in part) and not INDEXED.match(part):
                raise ScenarioError(
                    f"--set {key}: {part!r} is not a table's name or name[i] with i a whole number from 0 "
                    "(robots[0] is the first)"
                )
        node = document
        for i, name in enumerate(tables):
            node = _element(node, name, key) if INDEXED.match(name) else node.setdefault(name, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {key}: {'.'.join(tables[: i + 1])} is not a table")
        indexed = INDEXED.match(last)
        if indexed:
            array, index = _array(node, indexed, key)
            array[index] = value
        else:
            node[last] = value
    return document


# One table of an array of tables in a dotted key: `robots[1]`.
INDEXED = re.compile(r"^([A-Za-z_][A-Za-z0-9_-]*)\[(\d+)\]$")


def _element(node: dict, name: str, key: str) -> Any:
    array, index = _array(node, INDEXED.match(name), key)
    return array[index]


def _array(node: dict, match: re.Match, key: str) -> tuple[list, int]:
    """The array a `name[i]` part names, and i, checked to be in it."""
    name, index = match.group(1), int(match.group(2))
    array = node.get(name)
    if not isinstance(array, list):
        raise ScenarioError(f"--set {key}: {name} is not an array of tables ([[{name}]])")
    if index >= len(array):
        raise ScenarioError(f"--set {key}: {name}[{index}] is past the {len(array)} the scenario has")
    return array, index
