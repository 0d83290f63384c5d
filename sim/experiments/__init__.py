"""The experiments wing: many runs and their figures. Suites (scenario files against their [expect] tables),
sweeps (scenario x seed x values, locally or on Ray), each run in a process of its own, the benchmarks, and
the random scenarios they draw.

Its face names the modules the other wings use (they import from those modules themselves); importing one
loads nothing else of the wing.
"""

__all__ = ["bench", "suite", "sweep"]
