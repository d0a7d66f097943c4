"""Errors a user can cause. Each carries one sentence naming the thing at fault."""


class InputError(ValueError):
    """Bad input: unknown scene or key, bad value, overlapping objects, degenerate geometry.

    The CLI prints it as one ``error:`` line and exits with status 2.
    """


class SimulationError(RuntimeError):
    """The simulation went non-finite. ``frame`` is the first bad frame."""

    def __init__(self, message: str, frame: int):
        super().__init__(message)
        self.frame = frame
