"""lbmpc: learning-based model predictive control (nominal physics + learned residual, condensed du-QP)."""

from lbmpc._core import *  # noqa: F403  (re-export of the compiled core)
from lbmpc._core import __doc__ as _core_doc  # noqa: F401
from lbmpc.tracking import PathTracker, ReferenceFallbackWarning  # noqa: F401  (the one obvious way to track a path)

__version__ = "0.1.0"
