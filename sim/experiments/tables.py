"""The benchmarks' tables: printed as plain text, written as JSON (contract) and as BENCHMARKS.md."""

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Table:
    """A benchmark's table: its title, column headers, rows of values (numbers as measured), and a note under it."""

    title: str
    header: list[str]
    rows: list[list]
    note: str = ""

    def text(self) -> str:
        """Plain text with right-aligned columns, the note below."""
        cells = [self.header] + [[_fmt(v) for v in row] for row in self.rows]
        widths = [max(len(row[i]) for row in cells) for i in range(len(self.header))]
        lines = [self.title, "  ".join(h.rjust(w) for h, w in zip(self.header, widths))]
        lines.append("  ".join("-" * w for w in widths))
        lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells[1:]]
        return "\n".join(lines + ([self.note] if self.note else []))

    def json(self) -> dict:
        """{"title": ..., "rows": [{header as printed: value}, ...]}: values as measured, null where not finite."""
        return {"title": self.title, "rows": [dict(zip(self.header, map(_json_value, row))) for row in self.rows]}


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    return str(value)


def _json_value(value):
    """A cell as JSON: numbers as numbers (a number formatted for print, like "1.00003", too), null if not finite."""
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            return value
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value.item() if hasattr(value, "item") else value
