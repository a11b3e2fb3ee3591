"""The two kinds of failure a user is told about in one line."""


class InputError(ValueError):
    """A case file, an override or an option that petgran cannot accept."""


class ConvergenceError(RuntimeError):
    """A solver that stopped without reaching its tolerance; the message says
    why; ``residual``, ``iterations`` and ``history`` (rows of iteration,
    seconds, residual): where it stopped and how it got there, when known."""

    def __init__(self, message, residual=None, iterations=None, history=None, spent=False):
        super().__init__(message)
        self.residual, self.iterations, self.history = residual, iterations, history
        self.spent = spent          # stopped by a caller's budget, not by its own tests
        self.stress = None          # the last λ where the caller keeps it (a warm start)


def petsc_message(err):
    """A PETSc.Error in one line: PETSc's own last message line and the error code."""
    lines = [line.split("]", 1)[-1].strip() for line in str(err).splitlines() if line.strip()]
    code = lines[0] if lines else "unknown error"
    return f"{lines[-1]} ({code})" if len(lines) > 1 else code
