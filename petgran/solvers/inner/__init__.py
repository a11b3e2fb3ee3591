"""The inner SOCQP solver (37)/(43): one TAO Python context (:mod:`.context`)
over one class per method (:mod:`.projected_gradient`, :mod:`.admm`)."""
from . import admm, projected_gradient  # noqa: F401  (their options are declared on import)
from .context import FOLD_WINDOW, InnerSolver, Reason, inner_solver  # noqa: F401
