"""What a long command (`sweep`, `suite`, `bench`) has done so far, on one line of stderr: on a terminal redrawn in
place as each run ends (done of total, failures so far, the time left at the pace so far); anywhere else (a CI log,
a file) nothing until the command ends, then that one line."""

import sys
import time


class ProgressLine:
    """`what`: the command's name; `total` things to do (`unit`), `done` of them already (a resumed sweep's)."""

    def __init__(self, what: str, total: int, unit: str = "runs", done: int = 0, stream=None, live: bool | None = None):
        self.what, self.total, self.unit = what, total, unit
        self.done, self.fresh, self.failed = done, 0, 0
        self.stream = sys.stderr if stream is None else stream
        self.live = _is_terminal(self.stream) if live is None else live
        self.started = time.perf_counter()
        self.closed = False
        self._draw()

    def tick(self, failed: bool = False, note: str = "") -> None:
        """One more done (failed: it did not pass); note: what it was, shown beside the count."""
        self.done += 1
        self.fresh += 1
        self.failed += failed
        self._draw(note)

    def text(self, note: str = "") -> str:
        elapsed = time.perf_counter() - self.started
        left = self.total - self.done
        line = f"{self.what}: {self.done}/{self.total} {self.unit} done, {self.failed} failed"
        if left and self.fresh:
            line += f", about {_duration(elapsed / self.fresh * left)} left"
        elif not left:
            line += f" in {_duration(elapsed)}"
        return f"{line} ({note})" if note and left else line

    def _draw(self, note: str = "") -> None:
        if self.live:
            self.stream.write("\r\033[K" + self.text(note))
            self.stream.flush()

    def close(self) -> None:
        """The final line (on a terminal, the live one ended)."""
        if self.closed:
            return
        self.closed = True
        self.stream.write(("\r\033[K" if self.live else "") + self.text() + "\n")
        self.stream.flush()


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
