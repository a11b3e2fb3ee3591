"""The two kinds of failure a user is told about in one line."""


class InputError(ValueError):
    """A case file, an override or an option that petgran cannot accept."""


class ConvergenceError(RuntimeError):
    """A solver that stopped without reaching its tolerance; the message says why."""
