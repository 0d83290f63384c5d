"""The scenario wing: a scenario file (TOML, the contract's format) read, overridden by dotted keys, validated
field by field, and held as frozen configurations of every other wing.

Its face names the modules the other wings use (they import from those modules themselves); importing one
loads nothing else of the wing.
"""

__all__ = ["model", "overrides", "parse", "validate"]
