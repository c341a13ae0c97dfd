"""lbmpc: learning-based model predictive control (nominal physics + LSTM residual, condensed du-QP)."""

from lbmpc._core import *  # noqa: F403  (re-export of the compiled core)
from lbmpc._core import __doc__ as _core_doc  # noqa: F401

__version__ = "0.1.0"
