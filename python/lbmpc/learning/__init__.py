"""Residual learning (paper Sec. II, III-A, IV), one concept per module:

- ``datasets``: residuals of the nominal model, feature rows (through ``lbmpc.FeatureLayout``), windows, the split;
- ``normalization``: z-score statistics of features and targets;
- ``network``: the ResidualLSTM and its prediction on raw windows;
- ``training``: Adam on the normalized residual;
- ``model_file``: export to the .safetensors file that the C++ ``lbmpc.Lstm`` loads;
- ``fitting``: the Fig. 5 job of `lbmpc fit` (its settings: ``lbmpc.config``).
"""

from lbmpc.learning.datasets import (
    ResidualData,
    feature_rows,
    make_windows,
    residuals,
    split_trajectory_windows,
    split_windows,
)
from lbmpc.learning.fitting import FitResult, fit, fit_lstm, residual_metrics, state_layout
from lbmpc.learning.model_file import FORMAT_NAME, FORMAT_VERSION, REQUIRED_METADATA, export
from lbmpc.learning.network import ResidualLSTM, predict_raw
from lbmpc.learning.normalization import Normalization
from lbmpc.learning.training import train

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "REQUIRED_METADATA",
    "FitResult",
    "Normalization",
    "ResidualData",
    "ResidualLSTM",
    "export",
    "feature_rows",
    "fit",
    "fit_lstm",
    "make_windows",
    "predict_raw",
    "residual_metrics",
    "residuals",
    "split_trajectory_windows",
    "split_windows",
    "state_layout",
    "train",
]
