"""The testbed's two families of failure, as the command line's exit codes tell them apart.

Every error the testbed raises on purpose is one or the other; each says in words what is wrong, naming the
field, file or option, and `prefix` is what the CLI's line puts before it. Anything else that escapes is a
defect of the testbed's own (the CLI's "internal error").
"""


class BadInput(ValueError):
    """Input refused before anything runs (exit 2): a scenario, an option, a file, an address."""

    prefix = ""


class RunFailed(RuntimeError):
    """A run, plan or calibration that could not be carried through (exit 1)."""

    prefix = ""


class ControllerSilent(RunFailed):
    """A controller in another process (over OSC, or ROS 2) sent nothing for its timeout: the run cannot go on."""
